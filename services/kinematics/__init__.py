"""Robot models every part may use (the executor drives them, the recorder and viewers draw them)."""

"""Messages, key expressions, codec and scene model of hapticflow: the contract between services."""

"""Small operational tools (not services): the fault-injecting TCP relay."""

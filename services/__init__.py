"""hapticflow services: each a pure core plus a thin Zenoh adapter built on ``services.runtime``."""

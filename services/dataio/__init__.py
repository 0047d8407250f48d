"""Data I/O: sessions, importers, synthetic and real-reach generation, the bundle, MCAP files.

Stages and offline tools import it; it imports only ``schemas`` (and the runtime's lineage helpers
where a file records them).
"""

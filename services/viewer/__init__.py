"""``hapticflow view``: the cell in Rerun, live from the router or from a recording (see ``view.py``)."""

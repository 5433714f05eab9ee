"""Views of a system and a run: the network drawing and result plots (matplotlib)."""

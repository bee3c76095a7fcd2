"""Data side of vhop-htf."""

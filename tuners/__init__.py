"""tuners: see issues; filled by later work."""

"""agents: see issues; filled by later work."""

"""agents of the ztt toolkit."""

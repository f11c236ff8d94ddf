"""tuning of the ztt toolkit."""

"""Side-by-side measurements against peers (``make bench``); results go in the README."""

"""The training room: the Lightning loop (run), its module, data, feature cache and devices."""

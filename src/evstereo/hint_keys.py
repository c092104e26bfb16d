"""The sample keys of a frame's hints, one name for the data that carries them and the model that reads them."""

#: Sparse hinted disparity (pixels) and its confidence in [0, 1] (0: no hint), (1, H, W) per sample.
HINT_KEYS = ("hint_disparity", "hint_confidence")

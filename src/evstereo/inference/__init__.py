"""Prediction on recordings: the predictor, ``predict``, ``--follow``, the live stream and ONNX."""

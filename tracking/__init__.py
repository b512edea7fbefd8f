"""Tracking: video decoding, face detection, landmark models on onnxruntime (issue 3)."""

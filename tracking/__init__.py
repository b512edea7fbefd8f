"""Tracking: video decoding, face detection, landmark models (ONNX on onnxruntime), the tracking loop."""

from tracking._tflite_onnx import SUPPORTED as SUPPORTED_TFLITE_OPS
from tracking._tflite_onnx import convert_tflite, convert_tflite_file

__all__ = ["SUPPORTED_TFLITE_OPS", "convert_tflite", "convert_tflite_file"]

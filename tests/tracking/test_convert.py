"""The TFLite -> ONNX converter against the TFLite interpreter, on real face crops."""

import cv2
import numpy as np
import onnx
import onnxruntime as ort
import pytest
from skimage import data

from physrig import ModelConversionError
from tracking import convert_tflite

MODELS = {"face_detector": (128, lambda x: x / 127.5 - 1.0), "face_landmarks_detector": (256, lambda x: x / 255.0)}


@pytest.fixture(scope="module")
def model_dir():
    from pipeline import ensure_assets

    return ensure_assets()["face_landmarker"]


def face_crops(size):
    """The astronaut's face (a real photo shipped with scikit-image): centred, rotated, scaled, mirrored."""
    img = data.astronaut()
    cx, cy = 255.0, 110.0  # the face's centre in the 512x512 photo
    crops = []
    for angle, scale, mirror in [(0, 1.0, False), (30, 1.0, False), (-30, 0.8, False), (0, 1.4, True)]:
        M = cv2.getRotationMatrix2D((cx, cy), angle, scale * size / 220.0)
        M[:, 2] += (size / 2 - cx, size / 2 - cy)
        crop = cv2.warpAffine(img, M, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        crops.append(crop[:, ::-1] if mirror else crop)
    return [np.ascontiguousarray(c).astype(np.float32) for c in crops]


@pytest.mark.parametrize("name", list(MODELS))
def test_onnx_matches_the_tflite_interpreter(model_dir, name):
    from ai_edge_litert.interpreter import Interpreter

    size, normalize = MODELS[name]
    interp = Interpreter(model_path=str(model_dir / f"{name}.tflite"))
    interp.allocate_tensors()
    session = ort.InferenceSession(str(model_dir / f"{name}.onnx"), providers=["CPUExecutionProvider"])
    outputs = interp.get_output_details()
    for crop in face_crops(size):
        x = normalize(crop)[None].astype(np.float32)
        interp.set_tensor(interp.get_input_details()[0]["index"], x)
        interp.invoke()
        ours = session.run([d["name"] for d in outputs], {session.get_inputs()[0].name: x})
        for d, got in zip(outputs, ours):
            ref = interp.get_tensor(d["index"])
            assert got.shape == ref.shape
            scale = max(float(np.ptp(ref)), float(np.abs(ref).max()), 1.0)
            assert np.abs(got - ref).max() <= 1e-3 * scale, d["name"]


def test_landmarks_on_a_face_are_confident(model_dir):
    # The converted landmark model sees the real face: presence logit well above zero.
    session = ort.InferenceSession(str(model_dir / "face_landmarks_detector.onnx"), providers=["CPUExecutionProvider"])
    x = (face_crops(256)[0] / 255.0)[None].astype(np.float32)
    landmarks, presence, _ = session.run(None, {session.get_inputs()[0].name: x})
    assert 1.0 / (1.0 + np.exp(-presence.ravel()[0])) > 0.9
    pts = landmarks.reshape(478, 3)[:, :2]
    assert (pts > 0).all() and (pts < 256).all()


def test_prelus_and_channel_pads_are_convolutions(model_dir):
    # The network stays in onnxruntime's blocked layout: each of the 69 PReLUs is two 1x1
    # depthwise convolutions (x + (1 - alpha) * Relu(-x)), each channel-widening PAD a 1x1
    # convolution. Their values are checked against the interpreter above, over alphas
    # from -5.4 to 19.8.
    model = onnx.load(str(model_dir / "face_landmarks_detector.onnx"))
    ops = [n.op_type for n in model.graph.node]
    assert not {"PRelu", "Min", "Pad"} & set(ops)
    depthwise_1x1 = [n for n in model.graph.node if n.op_type == "Conv"
                     and {a.name: a for a in n.attribute}["kernel_shape"].ints == [1, 1]
                     and {a.name: a for a in n.attribute}.get("group", onnx.AttributeProto(i=1)).i > 1]
    assert len(depthwise_1x1) == 2 * 69
    assert ops.count("Relu") == 69


def test_blendshape_network_matches_the_tflite_interpreter(model_dir):
    # Its input: 146 of the landmarks the converted landmark model finds on the real face
    # (four crops), in pixels, and the same points with the mouth pulled open and the face
    # squashed sideways; its 52 sigmoid scores agree with the interpreter's to 1e-4.
    from ai_edge_litert.interpreter import Interpreter

    from tracking import LandmarkModel, Roi
    from tracking._blendshapes import SUBSET

    interp = Interpreter(model_path=str(model_dir / "face_blendshapes.tflite"))
    interp.allocate_tensors()
    session = ort.InferenceSession(str(model_dir / "face_blendshapes.onnx"), providers=["CPUExecutionProvider"])
    model = LandmarkModel(model_dir / "face_landmarks_detector.onnx")
    inputs = []
    for crop in face_crops(256):
        pts = model.run(crop.astype(np.uint8), Roi(128.0, 128.0, 256.0, 256.0, 0.0)).points
        inputs.append(pts[list(SUBSET)])
        opened = pts.copy()
        opened[[14, 17, 84, 87, 178, 181, 314, 317, 402, 405], 1] += 12.0  # the lower lip's points
        inputs.append(opened[list(SUBSET)])
        inputs.append(pts[list(SUBSET)] * (0.7, 1.0))
    spread = []
    for x in inputs:
        x = x[None].astype(np.float32)
        interp.set_tensor(interp.get_input_details()[0]["index"], x)
        interp.invoke()
        ref = interp.get_tensor(interp.get_output_details()[0]["index"])
        got = session.run(None, {session.get_inputs()[0].name: x})[0]
        assert got.shape == ref.shape == (52,)
        assert np.abs(got - ref).max() <= 1e-4
        spread.append(ref)
    assert np.ptp(np.array(spread), axis=0).max() > 0.3  # the inputs really differ in what they say


def test_unsupported_operator_is_named(model_dir, monkeypatch):
    from tracking import _tflite_onnx

    monkeypatch.setattr(_tflite_onnx, "SUPPORTED", tuple(op for op in _tflite_onnx.SUPPORTED if op != "MEAN"))
    blendshapes = (model_dir / "face_blendshapes.tflite").read_bytes()
    with pytest.raises(ModelConversionError, match=r"operator MEAN \(#0\) is not supported"):
        convert_tflite(blendshapes, "face_blendshapes.tflite")


def test_not_a_tflite_file():
    with pytest.raises(ModelConversionError, match="not a TFLite model"):
        convert_tflite(b"definitely not a flatbuffer" * 4, "junk.tflite")

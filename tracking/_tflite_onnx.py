"""physrig's own TFLite → ONNX converter, for the ops of MediaPipe's face models.

TFLite graphs are NHWC; ONNX convolutions are NCHW. Every 4-D tensor is carried in
NCHW inside the ONNX graph (one Transpose after each 4-D input, one before each 4-D
output or RESHAPE, whose meaning depends on the element order), so convolutions,
pooling and element-wise ops need no transposes in between. DEQUANTIZE of float16
constants is folded into float32 initializers.

PRELU with a per-channel alpha on an NCHW tensor is emitted as two depthwise 1x1
convolutions, ``x + Conv(Relu(Conv(x, -1)), 1 - alpha)`` (= ``x + (alpha - 1) * Min(x, 0)``):
onnxruntime fuses the Relu and the Add into the convolutions and, with ORT_ENABLE_ALL,
keeps the whole network in its blocked NCHWc layout. The element-wise form
``Relu(x) + alpha * Min(x, 0)`` (faster than ORT's own PRelu) breaks that layout at every
PReLU, with a reorder on each side. Other PReLUs take the element-wise form, one op
shorter. For the same reason a PAD that only adds zero channels (the residual blocks'
widening) is a 1x1 convolution by an identity embedding: no reorder is left inside the
network (docs/design.md, "The converter").
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import onnx
import tflite
from onnx import TensorProto, helper, numpy_helper

from physrig import ModelConversionError
from tracking._tflite_tensor_ops import NCHW_TO_NHWC as _NCHW_TO_NHWC
from tracking._tflite_tensor_ops import NHWC_TO_NCHW as _NHWC_TO_NCHW
from tracking._tflite_tensor_ops import TensorOps, options as _options

_OPS = {v: k for k, v in vars(tflite.BuiltinOperator).items() if not k.startswith("_")}
_DTYPES = {tflite.TensorType.FLOAT32: np.float32, tflite.TensorType.FLOAT16: np.float16,
           tflite.TensorType.INT32: np.int32, tflite.TensorType.INT64: np.int64, tflite.TensorType.UINT8: np.uint8,
           tflite.TensorType.INT8: np.int8}
SUPPORTED = ("DEQUANTIZE", "CONV_2D", "DEPTHWISE_CONV_2D", "PRELU", "RELU", "ADD", "SUB", "MUL", "DIV",
             "SQUARED_DIFFERENCE", "NEG", "SQRT", "RSQRT", "MEAN", "SUM", "TRANSPOSE", "STRIDED_SLICE",
             "MAX_POOL_2D", "PAD", "RESHAPE", "CONCATENATION", "LOGISTIC")


def _same_pads(size: int, kernel: int, stride: int, dilation: int) -> tuple[int, int]:
    """TensorFlow's SAME padding for one axis: the odd pixel goes at the end."""
    out = -(-size // stride)
    total = max((out - 1) * stride + (kernel - 1) * dilation + 1 - size, 0)
    return total // 2, total - total // 2


class _Converter(TensorOps):
    def __init__(self, buf: bytes, source: str):
        self.model = tflite.Model.GetRootAsModel(buf, 0)
        if self.model.SubgraphsLength() != 1:
            raise ModelConversionError(f"{source}: {self.model.SubgraphsLength()} subgraphs; one is supported")
        self.g = self.model.Subgraphs(0)
        self.source = source
        self.nodes: list = []
        self.inits: dict[str, np.ndarray] = {}
        self.names: dict[int, str] = {}
        self.nchw: set[int] = set()  # tensors carried transposed
        self.const: dict[int, np.ndarray] = {}
        self._uid = 0

    # -- tensors ---------------------------------------------------------------------
    def tensor(self, i: int):
        return self.g.Tensors(i)

    def shape(self, i: int) -> list[int]:
        return [int(d) for d in self.tensor(i).ShapeAsNumpy()] if self.tensor(i).ShapeLength() else []

    def constant(self, i: int) -> np.ndarray | None:
        if i in self.const:
            return self.const[i]
        t = self.tensor(i)
        data = self.model.Buffers(t.Buffer()).DataAsNumpy()
        if isinstance(data, int) or data.size == 0:
            return None
        dtype = _DTYPES.get(t.Type())
        if dtype is None:
            raise ModelConversionError(f"{self.source}: tensor {t.Name().decode()} has unsupported type {t.Type()}")
        arr = np.frombuffer(data.tobytes(), dtype=dtype).reshape(self.shape(i))
        self.const[i] = arr
        return arr

    def fresh(self, hint: str) -> str:
        self._uid += 1
        return f"{hint}__{self._uid}"

    def name(self, i: int) -> str:
        if i not in self.names:
            arr = self.constant(i)
            nm = self.tensor(i).Name().decode() or f"t{i}"
            if arr is not None:
                self.add_init(nm, arr.astype(np.float32) if arr.dtype == np.float16 else arr)
            self.names[i] = nm
        return self.names[i]

    def add_init(self, name: str, arr: np.ndarray) -> str:
        self.inits[name] = np.ascontiguousarray(arr)
        return name

    def node(self, op: str, inputs: list[str], output: str | None = None, **attrs) -> str:
        output = output or self.fresh(op)
        self.nodes.append(helper.make_node(op, inputs, [output], **attrs))
        return output

    def activation(self, x: str, fn: int, out: str) -> str:
        A = tflite.ActivationFunctionType
        if fn == A.NONE:
            return self.node("Identity", [x], out)
        if fn == A.RELU:
            return self.node("Relu", [x], out)
        if fn == A.RELU6:
            return self.node("Clip", [x, self.add_init(self.fresh("zero"), np.float32(0)),
                                      self.add_init(self.fresh("six"), np.float32(6))], out)
        if fn == A.RELU_N1_TO_1:
            return self.node("Clip", [x, self.add_init(self.fresh("m1"), np.float32(-1)),
                                      self.add_init(self.fresh("p1"), np.float32(1))], out)
        if fn == A.TANH:
            return self.node("Tanh", [x], out)
        raise ModelConversionError(f"{self.source}: fused activation {fn} is not supported")

    def as_nchw_const(self, arr: np.ndarray) -> np.ndarray:
        """A constant broadcast against an NHWC tensor, rearranged for the NCHW one."""
        a = arr.astype(np.float32)
        if a.ndim == 0:
            return a
        if a.ndim < 4:
            a = a.reshape((1,) * (4 - a.ndim) + a.shape)
        return np.transpose(a, _NHWC_TO_NCHW)

    # -- ops -----------------------------------------------------------------------------
    def convert(self) -> onnx.ModelProto:
        g = self.g
        inputs, outputs = [], []
        for k in range(g.InputsLength()):
            i = g.Inputs(k)
            nm = self.tensor(i).Name().decode()
            shp = self.shape(i)
            inputs.append(helper.make_tensor_value_info(nm, TensorProto.FLOAT, shp))
            if len(shp) == 4:
                self.names[i] = self.node("Transpose", [nm], self.fresh(nm + "_nchw"), perm=_NHWC_TO_NCHW)
                self.nchw.add(i)
            else:
                self.names[i] = nm
        for k in range(g.OperatorsLength()):
            op = g.Operators(k)
            code = self.model.OperatorCodes(op.OpcodeIndex())
            kind = _OPS.get(max(code.BuiltinCode(), code.DeprecatedBuiltinCode()), "UNKNOWN")
            if kind not in SUPPORTED:
                raise ModelConversionError(
                    f"{self.source}: operator {kind} (#{k}) is not supported by physrig's converter "
                    f"(supported: {', '.join(SUPPORTED)})"
                )
            getattr(self, "op_" + kind.lower())(op)
        for k in range(g.OutputsLength()):
            i = g.Outputs(k)
            nm = self.tensor(i).Name().decode()
            src = self.name(i)
            if i in self.nchw:
                self.node("Transpose", [src], nm, perm=_NCHW_TO_NHWC)
            else:
                self.node("Identity", [src], nm)
            outputs.append(helper.make_tensor_value_info(nm, TensorProto.FLOAT, self.shape(i)))
        graph = helper.make_graph(self.nodes, "physrig_" + Path(self.source).stem, inputs, outputs,
                                  [numpy_helper.from_array(v, k) for k, v in self.inits.items()])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="physrig")
        model.ir_version = 8
        onnx.checker.check_model(model)
        return model

    def _io(self, op):
        ins = [op.Inputs(j) for j in range(op.InputsLength())]
        return ins, op.Outputs(0)

    def op_dequantize(self, op):
        (src,), out = self._io(op)
        arr = self.constant(src)
        if arr is None:
            raise ModelConversionError(f"{self.source}: DEQUANTIZE of a non-constant tensor is not supported")
        self.const[out] = arr.astype(np.float32)

    def _conv(self, op, depthwise: bool):
        ins, out = self._io(op)
        x, w = ins[0], ins[1]
        opts = _options(op, tflite.DepthwiseConv2DOptions if depthwise else tflite.Conv2DOptions)
        W = self.constant(w).astype(np.float32)
        _, H, Wd, _ = self.shape(x)
        kh, kw = W.shape[1], W.shape[2]
        if depthwise:  # TFLite [1, kh, kw, C*M] -> ONNX [C*M, 1, kh, kw], one group per input channel
            group = self.shape(x)[3]
            W = np.transpose(W, (3, 0, 1, 2))
        else:  # [O, kh, kw, I] -> [O, I, kh, kw]
            group = 1
            W = np.transpose(W, (0, 3, 1, 2))
        sh, sw = opts.StrideH(), opts.StrideW()
        dh, dw = opts.DilationHFactor(), opts.DilationWFactor()
        if opts.Padding() == tflite.Padding.SAME:
            (t, b), (l, r) = _same_pads(H, kh, sh, dh), _same_pads(Wd, kw, sw, dw)
        else:
            t = b = l = r = 0
        inputs = [self.name(x), self.add_init(self.fresh("W"), W)]
        if len(ins) > 2 and ins[2] >= 0:
            inputs.append(self.add_init(self.fresh("B"), self.constant(ins[2]).astype(np.float32)))
        y = self.node("Conv", inputs, strides=[sh, sw], dilations=[dh, dw], pads=[t, l, b, r], group=group,
                      kernel_shape=[kh, kw])
        self.names[out] = self.activation(y, opts.FusedActivationFunction(), self.fresh("act"))
        self.nchw.add(out)

    def op_conv_2d(self, op):
        self._conv(op, depthwise=False)

    def op_depthwise_conv_2d(self, op):
        self._conv(op, depthwise=True)

    def op_prelu(self, op):
        (x, alpha), out = self._io(op)
        a = self.constant(alpha)
        if a is None:
            raise ModelConversionError(f"{self.source}: PRELU with a non-constant alpha is not supported")
        if x in self.nchw:
            a = self.as_nchw_const(a)
        channels = self.shape(x)[-1] if self.shape(x) else 0
        if x in self.nchw and a.size == channels:  # x + (1 - alpha) * Relu(-x) by 1x1 depthwise convolutions
            depthwise = {"group": channels, "kernel_shape": [1, 1]}
            minus_one = self.add_init(self.fresh("minus_one"), -np.ones((channels, 1, 1, 1), np.float32))
            one_minus_alpha = self.add_init(self.fresh("one_minus_alpha"),
                                            (1 - a.astype(np.float32)).reshape(channels, 1, 1, 1))
            neg = self.node("Relu", [self.node("Conv", [self.name(x), minus_one], **depthwise)])
            scaled = self.node("Conv", [neg, one_minus_alpha], **depthwise)
        else:  # x + (alpha - 1) * Min(x, 0)
            if "zero" not in self.inits:
                self.add_init("zero", np.zeros((), np.float32))
            neg = self.node("Min", [self.name(x), "zero"])
            scaled = self.node("Mul", [neg, self.add_init(self.fresh("alpha_m1"), a.astype(np.float32) - 1)])
        self.names[out] = self.node("Add", [self.name(x), scaled])
        if x in self.nchw:
            self.nchw.add(out)

    def op_relu(self, op):
        (x,), out = self._io(op)
        self.names[out] = self.node("Relu", [self.name(x)])
        if x in self.nchw:
            self.nchw.add(out)

    def op_logistic(self, op):
        (x,), out = self._io(op)
        self.names[out] = self.node("Sigmoid", [self.name(x)])
        if x in self.nchw:
            self.nchw.add(out)

    def _operand(self, i: int, layout_nchw: bool) -> str:
        arr = self.constant(i)
        if arr is not None and layout_nchw and i not in self.nchw:
            return self.add_init(self.fresh("c"), self.as_nchw_const(arr))
        return self.name(i)

    def op_max_pool_2d(self, op):
        (x,), out = self._io(op)
        opts = _options(op, tflite.Pool2DOptions)
        _, H, W, _ = self.shape(x)
        kh, kw, sh, sw = opts.FilterHeight(), opts.FilterWidth(), opts.StrideH(), opts.StrideW()
        if opts.Padding() == tflite.Padding.SAME:
            (t, b), (l, r) = _same_pads(H, kh, sh, 1), _same_pads(W, kw, sw, 1)
        else:
            t = b = l = r = 0
        y = self.node("MaxPool", [self.name(x)], kernel_shape=[kh, kw], strides=[sh, sw], pads=[t, l, b, r])
        self.names[out] = self.activation(y, opts.FusedActivationFunction(), self.fresh("act"))
        self.nchw.add(out)

    def op_pad(self, op):
        (x, p), out = self._io(op)
        pads = self.constant(p).astype(np.int64)  # (rank, 2): before, after per NHWC axis
        if x in self.nchw and len(pads) == 4 and not pads[:3].any():
            # Zero channels added: a 1x1 convolution by an identity embedding, which stays
            # in onnxruntime's blocked layout where a Pad would leave it.
            C = self.shape(x)[3]
            eye = np.zeros((C + pads[3].sum(), C, 1, 1), np.float32)
            eye[pads[3, 0] + np.arange(C), np.arange(C)] = 1.0
            self.names[out] = self.node("Conv", [self.name(x), self.add_init(self.fresh("channel_pad"), eye)],
                                        kernel_shape=[1, 1])
            self.nchw.add(out)
            return
        if x in self.nchw:
            pads = pads[_NHWC_TO_NCHW]
        onnx_pads = np.concatenate([pads[:, 0], pads[:, 1]])
        self.names[out] = self.node("Pad", [self.name(x), self.add_init(self.fresh("pads"), onnx_pads)], mode="constant")
        if x in self.nchw:
            self.nchw.add(out)

    def op_reshape(self, op):
        ins, out = self._io(op)
        x = ins[0]
        src = self.name(x)
        if x in self.nchw:  # reshape acts on NHWC element order
            src = self.node("Transpose", [src], perm=_NCHW_TO_NHWC)
        shape = np.asarray(self.shape(out), dtype=np.int64)
        y = self.node("Reshape", [src, self.add_init(self.fresh("shape"), shape)])
        if len(shape) == 4:
            y = self.node("Transpose", [y], perm=_NHWC_TO_NCHW)
            self.nchw.add(out)
        self.names[out] = y

    def op_concatenation(self, op):
        ins, out = self._io(op)
        opts = _options(op, tflite.ConcatenationOptions)
        rank = len(self.shape(out))
        axis = opts.Axis() % rank
        nchw = any(i in self.nchw for i in ins)
        if nchw and not all(i in self.nchw or self.constant(i) is not None for i in ins):
            raise ModelConversionError(f"{self.source}: CONCATENATION of tensors in different layouts")
        if nchw:
            axis = _NHWC_TO_NCHW.index(axis)
            self.nchw.add(out)
        y = self.node("Concat", [self._operand(i, nchw) for i in ins], axis=axis)
        self.names[out] = self.activation(y, opts.FusedActivationFunction(), self.fresh("act"))


def convert_tflite_file(src: Path, dst: Path) -> None:
    """Convert the TFLite model at ``src`` and write the ONNX model to ``dst``."""
    model = convert_tflite(Path(src).read_bytes(), str(src))
    Path(dst).write_bytes(model.SerializeToString())


def convert_tflite(data: bytes, source: str = "model.tflite") -> onnx.ModelProto:
    """Convert a TFLite flatbuffer to an ONNX model with the same inputs and outputs (NHWC).

    Raises
    ------
    ModelConversionError
        Naming the first operator or feature the converter does not support.
    """
    try:
        return _Converter(data, source).convert()
    except ModelConversionError:
        raise
    except (AttributeError, IndexError, ValueError, TypeError, struct.error) as exc:
        raise ModelConversionError(f"{source}: not a TFLite model this converter reads ({type(exc).__name__}: {exc})") from None

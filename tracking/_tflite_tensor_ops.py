"""The TFLite converter's element-wise, reduction and shape ops (those of MediaPipe's
blendshape network, an MLP-Mixer): a mixin of ``tracking._tflite_onnx._Converter``, whose
tensors it reads and writes. A tensor carried as NCHW keeps that layout where the op
allows (its axes mapped); an op that drops a dimension takes it back to NHWC first."""

from __future__ import annotations

import numpy as np
import tflite

from physrig import ModelConversionError

NHWC_TO_NCHW = [0, 3, 1, 2]
NCHW_TO_NHWC = [0, 2, 3, 1]


def options(op, cls):
    """The op's builtin options as an instance of the flatbuffer table ``cls``."""
    table = op.BuiltinOptions()
    opts = cls()
    opts.Init(table.Bytes, table.Pos)
    return opts


class TensorOps:
    def _binary(self, op, onnx_op: str, table=None) -> str:
        """An element-wise op of two tensors that broadcast (a constant rearranged to the
        NCHW one's layout); its fused activation applied."""
        (a, b), out = self._io(op)
        nchw = a in self.nchw or b in self.nchw
        if nchw and not ({a, b} <= self.nchw) and self.constant(a) is None and self.constant(b) is None:
            raise ModelConversionError(f"{self.source}: {onnx_op} of tensors in different layouts")
        y = self.node(onnx_op, [self._operand(a, nchw), self._operand(b, nchw)])
        if table is not None:  # the op's options table, with its fused activation
            y = self.activation(y, options(op, table).FusedActivationFunction(), self.fresh("act"))
        self.names[out] = y
        if nchw:
            self.nchw.add(out)
        return y

    def op_add(self, op):
        self._binary(op, "Add", tflite.AddOptions)

    def op_sub(self, op):
        self._binary(op, "Sub", tflite.SubOptions)

    def op_mul(self, op):
        self._binary(op, "Mul", tflite.MulOptions)

    def op_div(self, op):
        self._binary(op, "Div", tflite.DivOptions)

    def op_squared_difference(self, op):
        d = self._binary(op, "Sub")
        self.names[op.Outputs(0)] = self.node("Mul", [d, d])

    def _unary(self, op, *onnx_ops: str) -> None:
        (x,), out = self._io(op)
        y = self.name(x)
        for onnx_op in onnx_ops:
            y = self.node(onnx_op, [y])
        self.names[out] = y
        if x in self.nchw:
            self.nchw.add(out)

    def op_neg(self, op):
        self._unary(op, "Neg")

    def op_sqrt(self, op):
        self._unary(op, "Sqrt")

    def op_rsqrt(self, op):
        self._unary(op, "Sqrt", "Reciprocal")

    def _nhwc(self, i: int) -> str:
        """Tensor ``i`` in TFLite's own layout (transposed back if carried as NCHW)."""
        return self.node("Transpose", [self.name(i)], perm=NCHW_TO_NHWC) if i in self.nchw else self.name(i)

    def _axes(self, i: int, rank: int, nchw: bool) -> list[int]:
        """A constant list of TFLite axes, as axes of the ONNX tensor."""
        axes = [int(a) % rank for a in np.atleast_1d(self.constant(i))]
        return [NHWC_TO_NCHW.index(a) for a in axes] if nchw else axes

    def _reduce(self, op, onnx_op: str) -> None:
        (x, axes), out = self._io(op)
        keep = bool(options(op, tflite.ReducerOptions).KeepDims())
        nchw = x in self.nchw and keep  # a reduced rank leaves the 4-D layout
        src = self.name(x) if nchw else self._nhwc(x)
        ax = self._axes(axes, len(self.shape(x)), nchw)
        if onnx_op == "ReduceSum":  # an input from opset 13, an attribute of the others until 18
            y = self.node(onnx_op, [src, self.add_init(self.fresh("axes"), np.asarray(ax, np.int64))],
                          keepdims=int(keep))
        else:
            y = self.node(onnx_op, [src], axes=ax, keepdims=int(keep))
        self.names[out] = y
        if nchw:
            self.nchw.add(out)

    def op_mean(self, op):
        self._reduce(op, "ReduceMean")

    def op_sum(self, op):
        self._reduce(op, "ReduceSum")

    def op_transpose(self, op):
        (x, perm), out = self._io(op)
        p = [int(a) for a in self.constant(perm)]
        if x in self.nchw and len(p) == 4:
            # NCHW -> NHWC, the TFLite permutation, NHWC -> NCHW, composed into one.
            nhwc = [NCHW_TO_NHWC[a] for a in p]
            self.names[out] = self.node("Transpose", [self.name(x)], perm=[nhwc[a] for a in NHWC_TO_NCHW])
            self.nchw.add(out)
        else:
            self.names[out] = self.node("Transpose", [self._nhwc(x)], perm=p)

    def op_strided_slice(self, op):
        (x, begin, end, strides), out = self._io(op)
        o = options(op, tflite.StridedSliceOptions)
        if o.EllipsisMask() or o.NewAxisMask():
            raise ModelConversionError(f"{self.source}: STRIDED_SLICE with an ellipsis or new axes is not supported")
        shape = self.shape(x)
        rank = len(shape)
        b, e, st = (np.asarray(self.constant(i), np.int64).copy() for i in (begin, end, strides))
        shrink = [a for a in range(rank) if o.ShrinkAxisMask() >> a & 1]
        for a in range(rank):
            if o.BeginMask() >> a & 1:
                b[a] = 0 if st[a] > 0 else shape[a] - 1
            if o.EndMask() >> a & 1:
                e[a] = np.iinfo(np.int64).max if st[a] > 0 else np.iinfo(np.int64).min
            if a in shrink:
                e[a] = b[a] + 1
        nchw = x in self.nchw and not shrink
        src = self.name(x) if nchw else self._nhwc(x)
        axes = [NHWC_TO_NCHW.index(a) for a in range(rank)] if nchw else list(range(rank))
        y = self.node("Slice", [src] + [self.add_init(self.fresh(n), v) for n, v in
                                        (("starts", b), ("ends", e), ("axes", np.asarray(axes, np.int64)),
                                         ("steps", st))])
        if shrink:
            y = self.node("Squeeze", [y, self.add_init(self.fresh("axes"), np.asarray(shrink, np.int64))])
        self.names[out] = y
        if nchw:
            self.nchw.add(out)

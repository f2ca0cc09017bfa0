"""Export of the real EfficientNet-Lite0 torch module to a float32 TFLite flatbuffer, without TensorFlow.

The graph is written op by op with the TFLite schema that ``ai-edge-litert`` ships (its object API and
``flatbuffers.Builder``): every BatchNorm is folded into the convolution before it, ReLU6 is fused into the
convolutions, and the static 'SAME' padding of ``Conv2dStaticSamePadding`` becomes ``Padding.SAME`` (checked
for every convolution against TF's rule before anything is written). The file takes the normalised input of
the torch module, channels last, and gives its logits:

- input: float32 (1, S, S, 3), NHWC, already normalised as ``(x / 255 - 0.5) / 0.5``;
- output: float32 (1, 1000) logits (no softmax).

Ops: CONV_2D, DEPTHWISE_CONV_2D, ADD (identity skips), MEAN (over axes 1, 2) and FULLY_CONNECTED.
The tests of the TFLite runtime use it to get a real ``.tflite`` file; ``python tests/export_tflite.py``
exports Lite0 and prints how close the file is to torch.
"""

from __future__ import annotations

import math
import pathlib
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import flatbuffers
import numpy as np
import torch
from ai_edge_litert import schema_py_generated as tfl
from ai_edge_litert.interpreter import Interpreter
from numpy.typing import NDArray

from viewvote.networks import get_network
from viewvote.networks.runners import softmax
from viewvote.networks.runtimes import validation_images

FILE_IDENTIFIER = b"TFL3"
"""The file identifier of a TFLite flatbuffer."""

SCHEMA_VERSION = 3
"""The TFLite schema version written in ``Model.version``."""

TOLERANCE = 1e-4
"""Largest absolute probability difference from torch that :func:`main` accepts (as for any fp32 artifact)."""


@dataclass
class _Graph:
    """A single-subgraph TFLite model under construction: tensors, constant buffers, operators."""

    tensors: list[Any] = field(default_factory=list)
    buffers: list[Any] = field(default_factory=lambda: [tfl.BufferT()])  # buffer 0: the empty sentinel
    operators: list[Any] = field(default_factory=list)
    opcodes: dict[int, int] = field(default_factory=dict)  # builtin code -> index in operator_codes

    def tensor(self, name: str, shape: tuple[int, ...]) -> int:
        """Add a float32 activation tensor (no data) and return its index."""
        self.tensors.append(tfl.TensorT(shape=list(shape), type=tfl.TensorType.FLOAT32, buffer=0, name=name))
        return len(self.tensors) - 1

    def constant(self, name: str, data: NDArray[Any]) -> int:
        """Add a constant tensor (float32 or int32) holding ``data`` and return its index."""
        types = {np.dtype(np.float32): tfl.TensorType.FLOAT32, np.dtype(np.int32): tfl.TensorType.INT32}
        raw = np.ascontiguousarray(data, data.dtype.newbyteorder("<"))
        self.buffers.append(tfl.BufferT(data=np.frombuffer(raw.tobytes(), np.uint8)))
        self.tensors.append(tfl.TensorT(shape=list(data.shape), type=types[data.dtype], buffer=len(self.buffers) - 1, name=name))
        return len(self.tensors) - 1

    def operator(self, code: int, inputs: list[int], outputs: list[int], options_type: int, options: Any) -> None:
        """Add a builtin operator (version 1) reading ``inputs`` and writing ``outputs``."""
        index = self.opcodes.setdefault(code, len(self.opcodes))
        self.operators.append(
            tfl.OperatorT(
                opcodeIndex=index, inputs=inputs, outputs=outputs, builtinOptionsType=options_type, builtinOptions=options
            )
        )

    def serialise(self, inputs: list[int], outputs: list[int], description: str) -> bytes:
        """The finished flatbuffer (file identifier ``TFL3``, schema version 3)."""
        codes = sorted(self.opcodes, key=self.opcodes.__getitem__)
        operator_codes = [
            tfl.OperatorCodeT(
                deprecatedBuiltinCode=min(code, tfl.BuiltinOperator.PLACEHOLDER_FOR_GREATER_OP_CODES), builtinCode=code, version=1
            )
            for code in codes
        ]
        subgraph = tfl.SubGraphT(tensors=self.tensors, inputs=inputs, outputs=outputs, operators=self.operators, name="main")
        model = tfl.ModelT(
            version=SCHEMA_VERSION,
            operatorCodes=operator_codes,
            subgraphs=[subgraph],
            description=description,
            buffers=self.buffers,
        )
        builder = flatbuffers.Builder(1 << 20)
        builder.Finish(model.Pack(builder), file_identifier=FILE_IDENTIFIER)
        return bytes(builder.Output())


def _same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TF 'SAME' padding (before, after) of one spatial axis: the extra pixel, if odd, goes after."""
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


def _check_same_padding(conv: torch.nn.Conv2d, size: int, where: str) -> None:
    """Raise ``ValueError`` unless ``conv`` on a (size, size) input pads exactly like TFLite's ``Padding.SAME``.

    Parameters
    ----------
    conv : Conv2dStaticSamePadding
        The convolution; its ``static_padding`` is a ``ZeroPad2d((left, right, top, bottom))`` or an identity.
    size : int
        Height (= width) of its input.
    where : str
        Its name, for the error message.
    """
    kh, kw = conv.kernel_size
    sh, sw = conv.stride if len(conv.stride) == 2 else (conv.stride[0],) * 2
    pad = getattr(conv, "static_padding", None)
    padding = tuple(pad.padding) if isinstance(pad, torch.nn.ZeroPad2d) else (0, 0, 0, 0)
    expected = (*_same_padding(size, kw, sw), *_same_padding(size, kh, sh))
    if isinstance(conv.padding, str) or tuple(conv.padding) != (0, 0) or tuple(conv.dilation) != (1, 1):
        raise ValueError(f"{where}: unexpected conv padding {conv.padding!r} / dilation {conv.dilation!r}")
    if padding != expected:
        raise ValueError(f"{where}: static padding {padding} on a {size}px input is not TF 'SAME' {expected}")


def _fold(conv: torch.nn.Conv2d, bn: torch.nn.BatchNorm2d) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fold eval-mode ``bn`` into ``conv``: the torch-layout weight (out, in/groups, kh, kw) and bias (out,), float64."""
    if bn.running_mean is None or bn.running_var is None:
        raise ValueError("BatchNorm without running statistics cannot be folded")
    weight = conv.weight.detach().double().cpu().numpy()
    bias = conv.bias.detach().double().cpu().numpy() if conv.bias is not None else np.zeros(weight.shape[0])
    mean = bn.running_mean.detach().double().cpu().numpy()
    var = bn.running_var.detach().double().cpu().numpy()
    gamma = bn.weight.detach().double().cpu().numpy() if bn.weight is not None else np.ones_like(mean)
    beta = bn.bias.detach().double().cpu().numpy() if bn.bias is not None else np.zeros_like(mean)
    scale = gamma / np.sqrt(var + bn.eps)
    return weight * scale[:, None, None, None], (bias - mean) * scale + beta


def _conv_bn(
    graph: _Graph, x: int, size: int, conv: torch.nn.Conv2d, bn: torch.nn.BatchNorm2d, relu6: bool, name: str
) -> tuple[int, int]:
    """Add ``conv`` + folded ``bn`` (+ fused ReLU6) as CONV_2D or DEPTHWISE_CONV_2D.

    Parameters
    ----------
    graph : _Graph
        The graph to add to.
    x : int
        Index of the (1, size, size, C) input tensor.
    size : int
        Its height (= width).
    conv, bn : torch modules
        The convolution (``Conv2dStaticSamePadding``) and the BatchNorm after it.
    relu6 : bool
        Whether a ReLU6 follows (fused into the op).
    name : str
        Prefix of the tensor names.

    Returns
    -------
    (int, int)
        The index of the output tensor and its height (= width).
    """
    _check_same_padding(conv, size, name)
    weight, bias = _fold(conv, bn)
    out_channels, in_per_group = weight.shape[:2]
    stride = conv.stride[0]
    out_size = math.ceil(size / stride)
    activation = tfl.ActivationFunctionType.RELU6 if relu6 else tfl.ActivationFunctionType.NONE
    depthwise = conv.groups > 1
    if depthwise:
        if conv.groups != conv.in_channels or in_per_group != 1 or out_channels != conv.in_channels:
            raise ValueError(f"{name}: only depthwise convolutions with depth multiplier 1 are supported")
        filt = weight.transpose(1, 2, 3, 0)  # (out, 1, kh, kw) -> (1, kh, kw, out)
        code, options_type = tfl.BuiltinOperator.DEPTHWISE_CONV_2D, tfl.BuiltinOptions.DepthwiseConv2DOptions
        options: Any = tfl.DepthwiseConv2DOptionsT(
            padding=tfl.Padding.SAME, strideW=stride, strideH=stride, depthMultiplier=1, fusedActivationFunction=activation
        )
    else:
        filt = weight.transpose(0, 2, 3, 1)  # (out, in, kh, kw) -> (out, kh, kw, in)
        code, options_type = tfl.BuiltinOperator.CONV_2D, tfl.BuiltinOptions.Conv2DOptions
        options = tfl.Conv2DOptionsT(padding=tfl.Padding.SAME, strideW=stride, strideH=stride, fusedActivationFunction=activation)
    w = graph.constant(f"{name}/weight", filt.astype(np.float32))
    b = graph.constant(f"{name}/bias", bias.astype(np.float32))
    y = graph.tensor(f"{name}/output", (1, out_size, out_size, out_channels))
    graph.operator(code, [x, w, b], [y], options_type, options)
    return y, out_size


def _check_lite(module: Any) -> None:
    """Raise ``ValueError`` where ``module`` is not an EfficientNet-Lite that this exporter writes exactly."""
    params = module._global_params
    if params.local_pooling or params.relu_fn != "relu6":
        raise ValueError(f"not an EfficientNet-Lite (relu_fn={params.relu_fn!r}, local_pooling={params.local_pooling})")
    activations = [module._swish, *(block._swish for block in module._blocks)]
    if not all(isinstance(act, torch.nn.ReLU6) for act in activations):
        raise ValueError("every activation must be ReLU6 (was set_swish called?)")
    if any(block.has_se for block in module._blocks):
        raise ValueError("squeeze-excite blocks are not supported (EfficientNet-Lite has none)")


def export_lite0_tflite(module: Any, path: str | pathlib.Path) -> pathlib.Path:
    """Write ``module`` (an EfficientNet-Lite0 of ``efficientnet_lite_pytorch``) as a float32 TFLite file.

    The inference graph is exported (running BatchNorm statistics, dropout and drop-connect off) whatever
    mode the module is in; its weights are not changed.

    Parameters
    ----------
    module : efficientnet_lite_pytorch.EfficientNet
        The torch module, e.g. ``get_network("efficientnet_lite0", runtime="torch").module``.
    path : str or pathlib.Path
        Where to write the ``.tflite`` file (its folder must exist).

    Returns
    -------
    pathlib.Path
        ``path``. The file's input is float32 (1, S, S, 3) NHWC, normalised like the torch input
        (S = 224 for Lite0); its output float32 (1, num_classes) logits.

    Raises
    ------
    ValueError
        If the module has a part this exporter does not write exactly (squeeze-excite, swish, local pooling,
        a convolution whose static padding is not TF 'SAME', a depth multiplier other than 1).
    """
    _check_lite(module)
    size = int(module._global_params.image_size)
    graph = _Graph()
    x = graph.tensor("input", (1, size, size, 3))
    model_input = x
    with torch.no_grad():
        x, size = _conv_bn(graph, x, size, module._conv_stem, module._bn0, True, "stem")
        for i, block in enumerate(module._blocks):
            args, name = block._block_args, f"blocks.{i}"
            inputs = x
            if args.expand_ratio != 1:
                x, size = _conv_bn(graph, x, size, block._expand_conv, block._bn0, True, f"{name}/expand")
            x, size = _conv_bn(graph, x, size, block._depthwise_conv, block._bn1, True, f"{name}/depthwise")
            x, size = _conv_bn(graph, x, size, block._project_conv, block._bn2, False, f"{name}/project")
            # The very condition of MBConvBlock.forward: a stride given as a list ([1]) is not == 1 there.
            if block.id_skip and args.stride == 1 and args.input_filters == args.output_filters:
                shape = tuple(graph.tensors[x].shape)
                y = graph.tensor(f"{name}/add", shape)
                graph.operator(tfl.BuiltinOperator.ADD, [x, inputs], [y], tfl.BuiltinOptions.AddOptions, tfl.AddOptionsT())
                x = y
        x, size = _conv_bn(graph, x, size, module._conv_head, module._bn1, True, "head")
        channels = graph.tensors[x].shape[-1]
        axes = graph.constant("pool/axes", np.array([1, 2], np.int32))
        pooled = graph.tensor("pool/output", (1, channels))
        options = tfl.ReducerOptionsT(keepDims=False)
        graph.operator(tfl.BuiltinOperator.MEAN, [x, axes], [pooled], tfl.BuiltinOptions.ReducerOptions, options)
        fc_weight = graph.constant("fc/weight", module._fc.weight.detach().float().cpu().numpy())
        fc_bias = graph.constant("fc/bias", module._fc.bias.detach().float().cpu().numpy())
        logits = graph.tensor("logits", (1, module._fc.out_features))
        graph.operator(
            tfl.BuiltinOperator.FULLY_CONNECTED,
            [pooled, fc_weight, fc_bias],
            [logits],
            tfl.BuiltinOptions.FullyConnectedOptions,
            tfl.FullyConnectedOptionsT(),
        )
    data = graph.serialise([model_input], [logits], "EfficientNet-Lite0 (efficientnet_lite_pytorch), BatchNorm folded")
    path = pathlib.Path(path)
    path.write_bytes(data)
    return path


def tflite_logits(path: str | pathlib.Path, images_nhwc: NDArray[np.float32]) -> NDArray[np.float32]:
    """Logits of the TFLite file at ``path`` on a batch, run with LiteRT's ``Interpreter``.

    Parameters
    ----------
    path : str or pathlib.Path
        A file written by :func:`export_lite0_tflite`.
    images_nhwc : (N, S, S, 3) float32
        Normalised images, channels last.

    Returns
    -------
    (N, num_classes) float32
    """
    x = np.ascontiguousarray(images_nhwc, np.float32)
    interpreter = Interpreter(model_path=str(path))
    (inp,) = interpreter.get_input_details()
    (out,) = interpreter.get_output_details()
    if tuple(inp["shape"]) != x.shape:
        interpreter.resize_tensor_input(inp["index"], list(x.shape))
    interpreter.allocate_tensors()
    interpreter.set_tensor(inp["index"], x)
    interpreter.invoke()
    return np.array(interpreter.get_tensor(out["index"]), np.float32)


def check_against_torch(module: Any, path: str | pathlib.Path, images_nchw: NDArray[np.float32]) -> float:
    """Largest absolute difference of the softmax probabilities of torch and the TFLite file.

    Parameters
    ----------
    module : efficientnet_lite_pytorch.EfficientNet
        The torch module the file was exported from, in eval mode.
    path : str or pathlib.Path
        The file (:func:`export_lite0_tflite`).
    images_nchw : (N, 3, S, S) float32
        Normalised images, as the torch module takes them (the file gets them channels last).

    Returns
    -------
    float
        ``max |softmax(torch) - softmax(tflite)|`` over the batch and the classes.

    Raises
    ------
    ValueError
        If the module is in training mode, or torch and TFLite disagree on a top-1 class.
    """
    if module.training:
        raise ValueError("put the module in eval mode: the file is the inference graph")
    x = np.ascontiguousarray(images_nchw, np.float32)
    param = next(iter(module.parameters()))
    with torch.inference_mode():
        reference = softmax(module(torch.from_numpy(x).to(param.device)).float().cpu().numpy())
    probabilities = softmax(tflite_logits(path, x.transpose(0, 2, 3, 1)))
    top_torch, top_tflite = reference.argmax(1), probabilities.argmax(1)
    if not np.array_equal(top_torch, top_tflite):
        raise ValueError(f"top-1 differs: torch {top_torch.tolist()}, TFLite {top_tflite.tolist()}")
    return float(np.abs(reference - probabilities).max())


def main(out: str = "efficientnet_lite0.tflite") -> int:
    """Export the real Lite0 to ``out`` and compare it with torch on :func:`validation_images` (exit status)."""
    network = get_network("efficientnet_lite0", runtime="torch")
    module = network.module.eval()
    start = time.perf_counter()
    path = export_lite0_tflite(module, out)
    seconds = time.perf_counter() - start
    images = network.spec.preprocessing.normalise(validation_images(network.input_size, 4))
    diff = check_against_torch(module, path, images)
    print(f"{path}: {path.stat().st_size / 1e6:.2f} MB, exported in {seconds:.2f} s, max |dp| = {diff:.3g}")
    return 0 if diff <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))

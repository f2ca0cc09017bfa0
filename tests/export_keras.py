"""A Keras 3 copy of the real EfficientNet-Lite0 torch module, saved as a ``.keras`` file (a test helper).

:func:`export_lite0_keras` rebuilds the ``efficientnet_lite_pytorch`` module layer by layer as a
Keras functional model (channels last, on the torch backend) and copies its weights into it;
:func:`check_against_torch` loads the saved file back and compares it with the module.

The copy mirrors the module exactly:

- every ``Conv2dStaticSamePadding`` becomes a ``Conv2D`` / ``DepthwiseConv2D`` with
  ``padding="same"``: both pad like TensorFlow's ``'SAME'`` (the extra pixel of an odd total at the
  end: ``ZeroPad2d((0, 1, 0, 1))`` for a 3x3 stride-2 convolution of an even size), and the module's
  own padding is checked against that rule for every convolution before it is copied;
- BatchNorm stays a separate layer (gamma, beta, running mean and variance, the module's epsilon);
- ReLU6 is ``ReLU(max_value=6)``; the MBConv blocks have no squeeze-excite (Lite), an expand
  convolution only where ``expand_ratio != 1``, a linear projection, and the identity skip where
  the stride is 1 and the input and output widths agree (drop-connect is identity at inference);
- the head convolution, global average pooling, dropout (identity at inference) and ``_fc``.

The model takes the same normalised values as the module (``(x / 255 - 0.5) / 0.5``), channels
last, and ends at the 1000 logits (no softmax).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from viewvote.networks.keras_backend import import_keras
from viewvote.networks.runtimes import softmax


@contextmanager
def _quiet_numpy_copy_notice() -> Iterator[None]:
    """Silence numpy 2's notice that keras's torch tensors ignore ``__array__(copy=...)`` (keras's, harmless)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "__array__ implementation doesn't accept a copy keyword", DeprecationWarning)
        yield


def _same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TensorFlow ``'SAME'`` padding (before, after) of one spatial axis of length ``size``."""
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


def _checked_conv(conv: torch.nn.Conv2d, size: int, name: str) -> tuple[int, int, int]:
    """Check that ``conv`` is a bias-free square ``'SAME'`` convolution of a ``size`` x ``size`` input.

    Parameters
    ----------
    conv
        A ``Conv2dStaticSamePadding`` of the module.
    size
        Height (and width) of its input.
    name
        Its name in the module, for the error message.

    Returns
    -------
    tuple of int
        Kernel size, stride and output size.

    Raises
    ------
    ValueError
        The convolution has a bias, dilation, its own padding, a non-square kernel or stride, or
        a static padding other than ``'SAME'`` for ``size`` (a module built for another image size).
    """
    kernel_h, kernel_w = conv.kernel_size
    stride_h, stride_w = (int(s) for s in conv.stride)
    if conv.bias is not None or tuple(conv.dilation) != (1, 1) or tuple(conv.padding) != (0, 0):
        raise ValueError(f"{name}: expected a bias-free, undilated convolution without padding of its own")
    if kernel_h != kernel_w or stride_h != stride_w:
        raise ValueError(f"{name}: expected a square kernel and stride, got {conv.kernel_size} and {conv.stride}")
    before, after = _same_padding(size, kernel_h, stride_h)
    padding = tuple(getattr(conv.static_padding, "padding", (0, 0, 0, 0)))
    if padding != (before, after, before, after):
        raise ValueError(
            f"{name}: static padding {padding} is not TensorFlow 'SAME' padding {(before, after, before, after)} "
            f"of a {size}x{size} input"
        )
    return kernel_h, stride_h, -(-size // stride_h)


def _numpy(tensor: torch.Tensor) -> NDArray[np.float32]:
    """A float32 numpy copy of a parameter or buffer (on any device)."""
    return tensor.detach().float().cpu().numpy()


class _Builder:
    """Builds the Keras layers one by one and records the weights each one gets from the module."""

    def __init__(self, keras: Any) -> None:
        self.keras = keras
        self.weights: list[tuple[Any, list[NDArray[np.float32]]]] = []

    def conv(self, x: Any, conv: torch.nn.Conv2d, kernel: int, stride: int, name: str) -> Any:
        """A ``Conv2D`` (``groups == 1``) or ``DepthwiseConv2D`` (``groups == in == out``) with ``'same'`` padding."""
        weight = _numpy(conv.weight)  # (out, in / groups, kh, kw)
        if conv.groups == 1:
            layer = self.keras.layers.Conv2D(
                conv.out_channels, kernel, strides=stride, padding="same", use_bias=False, data_format="channels_last", name=name
            )
            kernel_value = weight.transpose(2, 3, 1, 0)  # (kh, kw, in, out)
        elif conv.groups == conv.in_channels == conv.out_channels:
            layer = self.keras.layers.DepthwiseConv2D(
                kernel, strides=stride, padding="same", use_bias=False, data_format="channels_last", name=name
            )
            kernel_value = weight.transpose(2, 3, 0, 1)  # (kh, kw, in, 1)
        else:
            raise ValueError(f"{name}: a grouped convolution ({conv.groups} groups) that is not depthwise")
        self.weights.append((layer, [kernel_value]))
        return layer(x)

    def batch_norm(self, x: Any, bn: torch.nn.BatchNorm2d, name: str) -> Any:
        """A ``BatchNormalization`` with the module's epsilon and statistics."""
        if not bn.affine or bn.running_mean is None or bn.running_var is None:
            raise ValueError(f"{name}: expected an affine BatchNorm2d with running statistics")
        layer = self.keras.layers.BatchNormalization(axis=-1, epsilon=bn.eps, momentum=1.0 - (bn.momentum or 0.0), name=name)
        values = [_numpy(bn.weight), _numpy(bn.bias), _numpy(bn.running_mean), _numpy(bn.running_var)]
        self.weights.append((layer, values))
        return layer(x)

    def relu6(self, x: Any, name: str) -> Any:
        """``ReLU(max_value=6)`` (torch's ``ReLU6``)."""
        return self.keras.layers.ReLU(max_value=6.0, name=name)(x)

    def dense(self, x: Any, fc: torch.nn.Linear, name: str) -> Any:
        """A ``Dense`` layer with the weights of ``fc`` (kernel (in, out))."""
        layer = self.keras.layers.Dense(fc.out_features, use_bias=fc.bias is not None, name=name)
        values = [_numpy(fc.weight).T] + ([_numpy(fc.bias)] if fc.bias is not None else [])
        self.weights.append((layer, values))
        return layer(x)

    def assign(self) -> None:
        """Copy the recorded weights into the (now built) layers, checking every shape."""
        for layer, values in self.weights:
            expected = [tuple(v.shape) for v in layer.weights]
            if expected != [v.shape for v in values]:
                raise ValueError(f"{layer.name}: Keras weights {expected} but torch gives {[v.shape for v in values]}")
            layer.set_weights(values)


def _build_keras_model(module: Any) -> Any:
    """The Keras functional model equal to the EfficientNet-Lite ``module``, its weights copied in.

    Parameters
    ----------
    module
        An ``efficientnet_lite_pytorch.EfficientNet`` (ReLU6, no squeeze-excite, no local pooling).

    Returns
    -------
    keras.Model
        Input (S, S, 3) channels last (S is the module's image size), output the logits.

    Raises
    ------
    ValueError
        The module is not such an EfficientNet-Lite, or a layer does not fit the rebuilt one.
    """
    keras = import_keras()
    params = module._global_params
    if params.relu_fn != "relu6" or params.local_pooling:
        raise ValueError(f"expected an EfficientNet-Lite (relu6, global pooling), got {params}")
    size = int(params.image_size)
    build = _Builder(keras)

    inputs = keras.Input(shape=(size, size, 3), dtype="float32", name="image")
    kernel, stride, size = _checked_conv(module._conv_stem, size, "_conv_stem")
    x = build.conv(inputs, module._conv_stem, kernel, stride, "stem_conv")
    x = build.batch_norm(x, module._bn0, "stem_bn")
    x = build.relu6(x, "stem_relu6")

    for i, block in enumerate(module._blocks):
        args = block._block_args
        if block.has_se:
            raise ValueError(f"_blocks.{i}: squeeze-excite is not part of EfficientNet-Lite")
        prefix = f"block{i}"
        shortcut = x
        if args.expand_ratio != 1:
            kernel, stride, size = _checked_conv(block._expand_conv, size, f"_blocks.{i}._expand_conv")
            x = build.conv(x, block._expand_conv, kernel, stride, f"{prefix}_expand_conv")
            x = build.batch_norm(x, block._bn0, f"{prefix}_expand_bn")
            x = build.relu6(x, f"{prefix}_expand_relu6")
        kernel, stride, size = _checked_conv(block._depthwise_conv, size, f"_blocks.{i}._depthwise_conv")
        x = build.conv(x, block._depthwise_conv, kernel, stride, f"{prefix}_depthwise_conv")
        x = build.batch_norm(x, block._bn1, f"{prefix}_depthwise_bn")
        x = build.relu6(x, f"{prefix}_depthwise_relu6")
        kernel, stride, size = _checked_conv(block._project_conv, size, f"_blocks.{i}._project_conv")
        x = build.conv(x, block._project_conv, kernel, stride, f"{prefix}_project_conv")
        x = build.batch_norm(x, block._bn2, f"{prefix}_project_bn")
        block_stride = args.stride[0] if isinstance(args.stride, list | tuple) else args.stride
        if block.id_skip and block_stride == 1 and args.input_filters == args.output_filters:
            x = keras.layers.Add(name=f"{prefix}_add")([x, shortcut])

    kernel, stride, size = _checked_conv(module._conv_head, size, "_conv_head")
    x = build.conv(x, module._conv_head, kernel, stride, "head_conv")
    x = build.batch_norm(x, module._bn1, "head_bn")
    x = build.relu6(x, "head_relu6")
    x = keras.layers.GlobalAveragePooling2D(data_format="channels_last", name="avg_pool")(x)
    x = keras.layers.Dropout(module._dropout.p, name="dropout")(x)
    logits = build.dense(x, module._fc, "fc")

    model = keras.Model(inputs, logits, name="efficientnet_lite0")
    build.assign()
    return model


def export_lite0_keras(module: Any, path: str | Path) -> Path:
    """Save a Keras 3 copy of the EfficientNet-Lite0 torch ``module`` as a ``.keras`` file.

    Parameters
    ----------
    module
        The real ``efficientnet_lite_pytorch`` module, e.g.
        ``get_network("efficientnet_lite0", runtime="torch").module.eval()``; only read.
    path
        Where to write the file; it must end with ``.keras``. Its folder is created.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        ``path`` does not end with ``.keras``, or ``module`` is not an EfficientNet-Lite whose
        layers the Keras model can mirror.

    Notes
    -----
    The model's input is (224, 224, 3) float32 channels last, already normalised like the module's
    (``(x / 255 - 0.5) / 0.5``); its output is the (1000,) logits, without softmax.
    """
    path = Path(path)
    if path.suffix != ".keras":
        raise ValueError(f"{path}: a Keras 3 model file must end with .keras")
    model = _build_keras_model(module)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _quiet_numpy_copy_notice():
        model.save(path)
    return path


def check_against_torch(module: Any, path: str | Path, images_nchw: NDArray[np.float32]) -> float:
    """Largest absolute softmax-probability difference between the saved Keras file and ``module``.

    Parameters
    ----------
    module
        The torch module the file was exported from (in eval mode).
    path
        The ``.keras`` file written by :func:`export_lite0_keras`; loaded with
        ``keras.saving.load_model(path, compile=False)``.
    images_nchw
        (N, 3, S, S) float32 images, normalised as the module expects; the Keras model gets them
        channels last.

    Returns
    -------
    float
        ``max |softmax(keras logits) - softmax(torch logits)|`` over all images and classes.

    Raises
    ------
    ValueError
        ``images_nchw`` is not an (N, 3, S, S) array.
    AssertionError
        The two disagree on the top-1 class of an image.
    """
    keras = import_keras()
    images = np.ascontiguousarray(images_nchw, dtype=np.float32)
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"expected (N, 3, S, S) images, got shape {images.shape}")
    param = next(iter(module.parameters()))
    with torch.inference_mode():
        torch_logits = module(torch.from_numpy(images).to(param.device)).float().cpu().numpy()
    model = keras.saving.load_model(Path(path), compile=False)
    with torch.inference_mode(), _quiet_numpy_copy_notice():
        keras_logits = keras.ops.convert_to_numpy(model(np.ascontiguousarray(images.transpose(0, 2, 3, 1)), training=False))
    torch_probs, keras_probs = softmax(torch_logits), softmax(np.asarray(keras_logits, dtype=np.float32))
    torch_top, keras_top = torch_probs.argmax(axis=1), keras_probs.argmax(axis=1)
    if not np.array_equal(torch_top, keras_top):
        raise AssertionError(f"top-1 classes differ: torch {torch_top.tolist()}, keras {keras_top.tolist()}")
    return float(np.abs(keras_probs - torch_probs).max())

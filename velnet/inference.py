"""One batched forward pass for every caller: training's evaluation, fc7 features, calibration, predict.

Inputs are uint8 images (N, 3, H, W); the network sees them as float [0, 1] and normalises its
own pixels (VelocityVGG.normalize). Precision 'auto' (the default) is bf16 autocast where the device has
bf16 arithmetic and fp32 elsewhere: on a CPU with AMX, benchmarks.train measured bf16 with channels_last at
3.2x (64 px, width 0.25) to 5.1x (224 px, width 1) the fp32 inference speed; on an AVX2-only CPU, where
bf16 is emulated, a quick training step in bf16 ran at 0.08x fp32 (docs/benchmarks.md).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np
import torch

from .errors import VelnetError

CPU = torch.device("cpu")


def native_bf16(device: torch.device = CPU) -> bool:
    """Whether `device` does bf16 arithmetic in hardware: a CUDA GPU that supports it, a CPU with AMX or AVX512-BF16."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    cpu = getattr(torch, "cpu", None)
    checks = [getattr(cpu, name, None) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")]
    return any(bool(f()) for f in checks if f is not None)


def resolve_precision(precision: str, device: torch.device = CPU) -> str:
    """'fp32' or 'bf16': 'auto' is bf16 where the device has bf16 arithmetic (native_bf16), else fp32."""
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return precision


def autocast(precision: str, device: torch.device = CPU):
    """bf16 autocast context for precision 'bf16' (and 'auto' where bf16 is native), a no-op for 'fp32'."""
    if resolve_precision(precision, device) == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_unit(images_u8: torch.Tensor) -> torch.Tensor:
    """uint8 images (N, 3, H, W) -> float32 in [0, 1], the network's input scale."""
    return images_u8.float() / 255.0


def batches(images_u8: torch.Tensor, batch_size: int, device: torch.device = CPU,
            channels_last: bool = False) -> Iterator[torch.Tensor]:
    """Consecutive float [0, 1] input batches (n, 3, H, W) of uint8 images, on `device`."""
    for i in range(0, len(images_u8), batch_size):
        x = to_unit(images_u8[i:i + batch_size].to(device))
        yield x.contiguous(memory_format=torch.channels_last) if channels_last else x


def batched_forward(fn: Callable[..., torch.Tensor], images_u8: torch.Tensor, batch_size: int = 128,
                    precision: str = "fp32", channels_last: bool = False, device: torch.device = CPU,
                    side: torch.Tensor | None = None) -> torch.Tensor | None:
    """fn over input batches under autocast, outputs float32 on the CPU concatenated (None for no images); where fn
    returns a tuple of tensors, a tuple of their concatenations.

    With `side` (N,) (a model's second input, the exposure time), fn gets each batch's slice of it too.
    """
    out = []
    for i, x in enumerate(batches(images_u8, batch_size, device, channels_last)):
        with autocast(precision, device):
            y = fn(x) if side is None else fn(x, side[i * batch_size:(i + 1) * batch_size].to(device))
            out.append(tuple(t.float().cpu() for t in y) if isinstance(y, tuple) else y.float().cpu())
    if not out:
        return None
    return tuple(torch.cat(parts) for parts in zip(*out)) if isinstance(out[0], tuple) else torch.cat(out)


def exposure_side(model, exposure_s) -> torch.Tensor | None:
    """The exposure times (N,) in s a model takes beside its images; None for a model without that input."""
    if not model.cfg.takes_exposure:
        return None
    if exposure_s is None:
        raise VelnetError("this model takes each frame's exposure time as a second input (model.exposure_input, or a "
                          "motion_field model's solve); the data has no exposure_s (predict: give --exposure-s or an "
                          "image with EXIF ExposureTime)")
    return torch.as_tensor(np.asarray(exposure_s, np.float32)).reshape(-1)


def prepare(model: torch.nn.Module, channels_last: bool = False) -> torch.nn.Module:
    """Eval mode, and channels_last weights when asked (done outside inference mode: weights stay autograd-usable)."""
    model.eval()
    if channels_last:
        model.to(memory_format=torch.channels_last)
    return model


def predict_batches(model, images_u8: torch.Tensor, batch_size: int = 64, precision: str = "fp32",
                    channels_last: bool = False, device: torch.device = CPU, exposure_s=None) -> np.ndarray:
    """Predictions (N,) in the model's target units (m/s for speed) of uint8 images (N, 3, H, W).

    exposure_s (N,) in s: each frame's exposure time, read only by a model with the exposure input.
    """
    side = exposure_side(model, exposure_s)
    prepare(model, channels_last)
    with torch.inference_mode():
        y = batched_forward(lambda x, *e: model.to_mps(model(x, *e).float()), images_u8, batch_size, precision,
                            channels_last, device, side)
    return y.numpy() if y is not None else np.zeros(0)


def one_pass(model, images_u8: torch.Tensor, exposure_s=None, batch_size: int = 64
             ) -> tuple[np.ndarray, np.ndarray, torch.Tensor | None]:
    """What predict and the tracks read of uint8 images (N, 3, H, W), from one forward pass a frame (fp32):
    predictions (N,) or (N, D) in target units, OOD features (N, F) float64 (calibration.ood_features'), and the
    trunk's output (N, ...) (a motion-field model's dense field and log depth, (N, 3, h, w))."""
    def all_of(x, *e):
        """The pass of one batch, its prediction in target units."""
        y, stats, trunk = model.forward_all(x, *e)
        return model.to_mps(y.float()), stats, trunk

    side = exposure_side(model, exposure_s)
    prepare(model)
    with torch.inference_mode():
        out = batched_forward(all_of, images_u8, batch_size, side=side)
    if out is None:
        return np.zeros(0), np.zeros((0, 0)), None
    pred, feats, trunk = out
    return pred.numpy(), feats.double().numpy(), trunk


LAYERS = ("fc7", "conv3", "conv4", "conv5")


def layer_fn(model, layer: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """(N, 3, H, W) -> (N, D) features of a layer: post-ReLU fc7, or a conv block's output averaged over space.

    Pooling a block keeps what its channels respond to anywhere in the image (blur streaks), not where:
    fc7 of a 64 px input sees a 2x2 map, a pooled block 3 an 8x8 one.
    """
    if layer == "fc7":
        return model.fc7
    if layer not in LAYERS:
        raise ValueError(f"feature layer: one of {', '.join(LAYERS)}, got '{layer}'")
    block = int(layer[-1]) - 1
    return lambda x: model.block_outputs(x)[block].mean(dim=(2, 3))


def layer_features(model, images_u8: torch.Tensor, layer: str = "fc7", batch_size: int = 128) -> np.ndarray:
    """Features (N, D) float32 of a layer (layer_fn) for uint8 images, precision 'auto' with channels_last."""
    prepare(model, channels_last=True)
    with torch.inference_mode():
        y = batched_forward(layer_fn(model, layer), images_u8, batch_size, "auto", channels_last=True)
    if y is None:
        with torch.inference_mode():
            dim = layer_fn(model, layer)(torch.zeros(1, 3, 32, 32)).shape[1]
        return np.zeros((0, dim), np.float32)
    return y.numpy()


def fc7_features(model, images_u8: torch.Tensor, batch_size: int = 128) -> np.ndarray:
    """Post-ReLU fc7 features (N, fc7_dim) float32 of uint8 images, precision 'auto' with channels_last."""
    return layer_features(model, images_u8, "fc7", batch_size)

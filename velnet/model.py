"""The study's model: torchvision VGG16 (13 conv + 3 FC), last layer replaced by one output per target.

width = 1.0 is `torchvision.models.vgg16` (or `vgg16_bn`) with classifier[6] = Linear(4096, 1).
width < 1 scales every conv channel count and the FC size, built with torchvision's own
`make_layers` and `VGG`, so the topology is the same. Inputs are RGB in [0, 1], (N, 3, H, W);
ImageNet normalisation happens inside the model. The output is the (normalised) target.

With `exposure_input`, the frame's exposure time (N,) in seconds is a second input: its standardised
log joins fc6's output as one more input of fc7, so two layers (fc7, the output) can combine it with
what the image shows (speed = blur / (exposure x f / Z) is a product, which one linear layer cannot
make). Every other layer is unchanged.
"""

from __future__ import annotations

import os

import torch
from torch import nn
from torchvision.models import vgg as tv_vgg

from .config import ModelConfig
from .errors import VelnetError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
VGG16_CFG = tv_vgg.cfgs["D"]  # 13 conv layers in 5 blocks
DEPTH_CODE_MEAN, DEPTH_CODE_STD = 0.3, 0.2  # the depth channel's standardisation (its code in [0, 1])
ROW_TIME_STD = 12 ** -0.5  # the row-time channel's spread: rows uniform over [-0.5, 0.5] of the readout


def scaled_cfg(width: float) -> list:
    """VGG16's layer list with conv channels scaled by `width` (at least 8)."""
    return [v if v == "M" else max(8, int(round(v * width))) for v in VGG16_CFG]


def _scaled_vgg(layers: list, cfg: ModelConfig) -> tv_vgg.VGG:
    """torchvision's VGG on a scaled layer list, its conv layers initialised as torchvision does, no classifier yet.

    VGG's constructor always builds the full-size classifier (25088 x 4096 and 4096 x 4096, 120 M weights) and
    initialises it: 4-5 CPU-s a model, thrown away, for a classifier that is replaced. It is built on the meta
    device instead (no memory, no initialisation); the caller sets the classifier.
    """
    features = tv_vgg.make_layers(layers, batch_norm=cfg.batch_norm)
    with torch.device("meta"):
        vgg = tv_vgg.VGG(features, num_classes=1, init_weights=False, dropout=cfg.dropout)
    for m in features.modules():  # torchvision's init_weights, on the conv layers
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    return vgg


def dilate_early_blocks(features: nn.Sequential, dilation: int) -> None:
    """Dilate the second convolution of VGG blocks 1 and 2 in place (padding = dilation: same sizes, same weights)."""
    convs, block = [], 0
    for layer in features:
        if isinstance(layer, nn.MaxPool2d):
            block += 1
        elif isinstance(layer, nn.Conv2d) and block < 2:
            convs.append((block, layer))
    for b in (0, 1):
        conv = [c for k, c in convs if k == b][-1]
        conv.dilation, conv.padding = (dilation, dilation), (dilation, dilation)


def block_statistics(blocks: list[torch.Tensor]) -> torch.Tensor:
    """Channel means and stds (N, 2 * sum of block widths) of each conv block's output: the OOD features."""
    parts = []
    for b in blocks:
        parts += [b.mean(dim=(2, 3)), b.std(dim=(2, 3), correction=0)]
    return torch.cat(parts, dim=1)


class VelocityVGG(nn.Module):
    """VGG16 regressor; forward(x (N, 3, H, W) in [0, 1]) -> (N,) normalised target, or (N, D) for D targets."""

    def __init__(self, cfg: ModelConfig, n_outputs: int = 1):
        super().__init__()
        self.cfg = cfg
        self.n_outputs = int(n_outputs)
        if cfg.width == 1.0:
            ctor = tv_vgg.vgg16_bn if cfg.batch_norm else tv_vgg.vgg16
            self.vgg = ctor(weights=None, dropout=cfg.dropout)
            self.vgg.classifier[6] = nn.Linear(4096, self.n_outputs)
        else:
            layers = scaled_cfg(cfg.width)
            fc = max(64, int(round(4096 * cfg.width)))
            self.vgg = _scaled_vgg(layers, cfg)
            c = [v for v in layers if v != "M"][-1]
            self.vgg.classifier = nn.Sequential(
                nn.Linear(c * 7 * 7, fc), nn.ReLU(True), nn.Dropout(cfg.dropout),
                nn.Linear(fc, fc), nn.ReLU(True), nn.Dropout(cfg.dropout), nn.Linear(fc, self.n_outputs))
            for m in self.vgg.classifier:
                if isinstance(m, nn.Linear):
                    nn.init.normal_(m.weight, 0, 0.01)
                    nn.init.zeros_(m.bias)
        if cfg.dilation != 1:
            dilate_early_blocks(self.vgg.features, cfg.dilation)
        # Input channels beyond RGB: the depth code (a fourth channel of the input, velnet.data.depth_code) and
        # each row's readout time (added here, from the input's height: model.row_time_input).
        channels = 3 + int(cfg.depth_input)
        if channels + int(cfg.row_time_input) > 3:
            first = self.vgg.features[0]
            self.vgg.features[0] = nn.Conv2d(channels + int(cfg.row_time_input), first.out_channels, 3, padding=1)
            nn.init.kaiming_normal_(self.vgg.features[0].weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(self.vgg.features[0].bias)
        self.row_time_input = bool(cfg.row_time_input)
        # torchvision's in-place ReLUs would overwrite fc6/fc7 outputs; keep them so probes can read them.
        for i in (1, 4):
            self.vgg.classifier[i].inplace = False
        if cfg.exposure_input:
            fc7 = self.vgg.classifier[3]
            self.vgg.classifier[3] = nn.Linear(fc7.in_features + 1, fc7.out_features)
            nn.init.normal_(self.vgg.classifier[3].weight, 0, 0.01)  # torchvision's VGG initialisation
            nn.init.zeros_(self.vgg.classifier[3].bias)
            # log-exposure standardisation, set from the training split like the target's (train.init_or_resume)
            self.register_buffer("exposure_log_mean", torch.zeros(()))
            self.register_buffer("exposure_log_std", torch.ones(()))
        mean, std = (*IMAGENET_MEAN, DEPTH_CODE_MEAN)[:channels], (*IMAGENET_STD, DEPTH_CODE_STD)[:channels]
        self.register_buffer("pixel_mean", torch.tensor(mean).view(1, channels, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(std).view(1, channels, 1, 1), persistent=False)
        # One number for one target (the study's checkpoints), one per target otherwise.
        shape = () if self.n_outputs == 1 else (self.n_outputs,)
        self.register_buffer("target_mean", torch.zeros(shape))
        self.register_buffer("target_std", torch.ones(shape))

    @property
    def fc7_dim(self) -> int:
        """Size of the penultimate (fc7) layer: 4096 at width 1."""
        return self.vgg.classifier[3].out_features

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """RGB (N, 3, H, W) in [0, 1] (and the depth code, channel 4, with depth_input) -> the first convolution's
        input, ImageNet-normalised, with row_time_input each row's readout time as a last channel (unit variance)."""
        x = (x - self.pixel_mean) / self.pixel_std
        if not self.row_time_input:
            return x
        n, _, h, w = x.shape
        rows = ((torch.arange(h, device=x.device, dtype=x.dtype) + 0.5) / h - 0.5) / ROW_TIME_STD
        return torch.cat([x, rows.view(1, 1, h, 1).expand(n, 1, h, w)], dim=1)

    def block_outputs(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The output of each of the five conv blocks (after its max-pool), for x (N, 3, H, W) in [0, 1]."""
        return self._conv_pass(x)[0]

    def _conv_pass(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """One pass of the conv layers: each block's output after its max-pool, and the last layer's output."""
        x, out = self.normalize(x), []
        for layer in self.vgg.features:
            x = layer(x)
            if isinstance(layer, nn.MaxPool2d):
                out.append(x)
        return out, x

    def trunk_from_blocks(self, blocks: list[torch.Tensor], last: torch.Tensor) -> torch.Tensor:
        """trunk()'s output from one conv pass (_conv_pass): adaptive pool and flatten of the last layer, (N, C*7*7)."""
        return torch.flatten(self.vgg.avgpool(last), 1)

    def forward_all(self, x: torch.Tensor, exposure_s: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One pass for predict and the tracks: (the normalised prediction (N,) or (N, D), the OOD statistics of the
        conv blocks (N, F) (block_statistics), the trunk's output (the dense field of a motion-field model))."""
        blocks, last = self._conv_pass(x)
        features = self.trunk_from_blocks(blocks, last)
        return self.head(features, exposure_s), block_statistics(blocks), features

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The convolutional trunk (timm's forward_features): normalise, conv blocks, adaptive pool, flatten: (N, C*7*7)."""
        x = self.vgg.avgpool(self.vgg.features(self.normalize(x)))
        return torch.flatten(x, 1)

    def exposure_code(self, exposure_s: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
        """Exposure times (N,) in s -> the standardised log exposure (N, 1) in `like`'s dtype and device."""
        if exposure_s is None:
            raise VelnetError("this model takes the frame's exposure time as a second input (model.exposure_input); "
                              "give exposure_s")
        e = torch.as_tensor(exposure_s, dtype=torch.float32, device=like.device).reshape(-1, 1)
        if e.shape[0] != like.shape[0]:
            raise VelnetError(f"exposure_s: {e.shape[0]} values for {like.shape[0]} images")
        if not bool(torch.isfinite(e).all()) or not bool((e > 0).all()):
            raise VelnetError("exposure_s: every exposure time must be a positive number of seconds")
        return ((e.log() - self.exposure_log_mean) / self.exposure_log_std).to(like.dtype)

    def _fc7_input(self, features: torch.Tensor, exposure_s: torch.Tensor | None) -> torch.Tensor:
        """fc6 (with its ReLU and dropout) on trunk features, joined by the exposure code where the model takes it."""
        c = self.vgg.classifier
        h = c[2](c[1](c[0](features)))
        return torch.cat([h, self.exposure_code(exposure_s, h)], dim=1) if self.cfg.exposure_input else h

    def head(self, features: torch.Tensor, exposure_s: torch.Tensor | None = None) -> torch.Tensor:
        """The classifier (fc6, fc7, the output layer) on trunk features (and exposure_s (N,) in s) -> (N,)."""
        if not self.cfg.exposure_input:
            y = self.vgg.classifier(features)
        else:
            c = self.vgg.classifier
            y = c[6](c[5](c[4](c[3](self._fc7_input(features, exposure_s)))))
        return y.squeeze(1) if self.n_outputs == 1 else y

    def forward(self, x: torch.Tensor, exposure_s: torch.Tensor | None = None) -> torch.Tensor:
        """(N, 3, H, W) in [0, 1] (and exposure_s (N,) in s where the model takes it) -> (N,) or (N, D), normalised."""
        return self.head(self.trunk(x), exposure_s)

    def fc7(self, x: torch.Tensor, pre_relu: bool = False, exposure_s: torch.Tensor | None = None) -> torch.Tensor:
        """fc7 features (N, fc7_dim): post-ReLU by default (what the probes use), or pre-ReLU."""
        c = self.vgg.classifier
        h = c[3](self._fc7_input(self.trunk(x), exposure_s))
        return h if pre_relu else c[4](h)

    def to_mps(self, y: torch.Tensor) -> torch.Tensor:
        """Undo target normalisation: normalised prediction (N,) or (N, D) -> each target's units (m/s for speed)."""
        return y * self.target_std + self.target_mean


def build_model(cfg: ModelConfig, n_outputs: int = 1) -> VelocityVGG:
    """Build the regressor (one output per target); loads local ImageNet weights when `cfg.pretrained` names a file."""
    model = VelocityVGG(cfg, n_outputs)
    if cfg.pretrained:
        load_imagenet_weights(model, cfg.pretrained)
    return model


def load_imagenet_weights(model: VelocityVGG, path: str | os.PathLike) -> list[str]:
    """Load a torchvision-format VGG16 state_dict (all layers but the replaced last one); returns keys loaded."""
    if model.cfg.width != 1.0:
        raise VelnetError(f"model.pretrained needs model.width = 1.0 (ImageNet VGG16), got {model.cfg.width}")
    if not os.path.isfile(path):
        raise VelnetError(f"pretrained weights not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or not a torch file
        raise VelnetError(f"pretrained weights {path}: not a readable state_dict ({type(exc).__name__})") from None
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise VelnetError(f"pretrained weights {path}: not a state_dict of tensors")
    target = model.vgg.state_dict()
    wanted = {k for k in target if not k.startswith("classifier.6.")}
    missing = sorted(wanted - set(state))
    if missing:
        kind = "vgg16_bn" if model.cfg.batch_norm else "vgg16"
        raise VelnetError(f"pretrained weights {path}: not a torchvision {kind} state_dict "
                          f"(missing {len(missing)} keys, e.g. '{missing[0]}')")
    # With the exposure input fc7 has one more input column: ImageNet's fc7 fills the others.
    widened = {"classifier.3.weight"} if model.cfg.exposure_input else set()
    for k in wanted:
        shape = target[k][:, :-1].shape if k in widened else target[k].shape
        if state[k].shape != shape:
            raise VelnetError(f"pretrained weights {path}: '{k}' has shape {tuple(state[k].shape)}, "
                              f"expected {tuple(shape)}")
    load = {k: state[k] for k in wanted - widened}
    for k in widened:
        load[k] = torch.cat([state[k], target[k][:, -1:]], dim=1)
    model.vgg.load_state_dict(load, strict=False)
    return sorted(wanted)


def euclidean_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The study's eq. 3: L = 1/(2N) sum ||y_hat - y||^2, over (N,) or (N, D)."""
    diff = (pred - target).reshape(pred.shape[0], -1)
    return 0.5 * diff.pow(2).sum(dim=1).mean()

"""Model tests over every variant: shapes, finite outputs, gradients, ImageNet weights, fc7, loss."""

import pytest
import torch
import torchvision

from velnet.config import ModelConfig
from velnet.errors import VelnetError
from velnet.model import build_model, euclidean_loss

VARIANTS = [(w, bn) for w in (0.0625, 0.125, 0.25) for bn in (True, False)]


@pytest.mark.parametrize("width, bn", VARIANTS)
def test_small_variants_forward_backward(width, bn):
    torch.manual_seed(0)
    model = build_model(ModelConfig(width=width, batch_norm=bn))
    x = torch.rand(4, 3, 48, 48)
    y = model(x)
    assert y.shape == (4,) and torch.isfinite(y).all()
    euclidean_loss(y, torch.randn(4)).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"{name} got a zero gradient"
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    fcs = [m for m in model.modules() if isinstance(m, torch.nn.Linear)]
    assert len(convs) == 13 and len(fcs) == 3 and fcs[-1].out_features == 1


@pytest.mark.parametrize("width, bn", VARIANTS)
def test_small_variants_initialise_their_convs_as_torchvision_does(width, bn):
    """The scaled VGG skips torchvision's full-size classifier (built on the meta device), not its conv init:
    kaiming-normal weights over fan-out, zero biases, batch norms at 1 and 0."""
    from torchvision.models import vgg as tv_vgg

    from velnet.model import scaled_cfg

    torch.manual_seed(3)
    model = build_model(ModelConfig(width=width, batch_norm=bn))
    assert not any(t.is_meta for t in (*model.parameters(), *model.buffers()))
    for m in model.vgg.features.modules():
        if isinstance(m, torch.nn.Conv2d):
            fan_out = m.out_channels * m.kernel_size[0] * m.kernel_size[1]
            assert m.weight.std().item() == pytest.approx((2.0 / fan_out) ** 0.5, rel=0.1)
            assert m.weight.mean().abs().item() < 0.1 * m.weight.std().item() and not m.bias.any()
        elif isinstance(m, torch.nn.BatchNorm2d):
            assert (m.weight == 1).all() and not m.bias.any()
    with torch.device("meta"):  # torchvision's, for its layer names and its size (no memory)
        ref = tv_vgg.VGG(tv_vgg.make_layers(scaled_cfg(width), batch_norm=bn), num_classes=1, init_weights=False)
    assert [k for k in model.vgg.features.state_dict()] == [k for k in ref.features.state_dict()]
    assert sum(p.numel() for p in model.parameters()) < 0.1 * sum(p.numel() for p in ref.parameters())


@pytest.mark.parametrize("bn", [False, True])
def test_width_one_is_torchvision_vgg16(bn):
    model = build_model(ModelConfig(width=1.0, batch_norm=bn))
    ref = (torchvision.models.vgg16_bn if bn else torchvision.models.vgg16)(weights=None)
    ours = {k: v.shape for k, v in model.vgg.state_dict().items()}
    theirs = {k: v.shape for k, v in ref.state_dict().items()}
    assert set(ours) == set(theirs)
    for k in ours:
        expected = (1, 4096) if k == "classifier.6.weight" else (1,) if k == "classifier.6.bias" else theirs[k]
        assert tuple(ours[k]) == tuple(expected), k
    if not bn:
        model.eval()
        with torch.no_grad():
            y = model(torch.rand(1, 3, 224, 224))
            f = model.fc7(torch.rand(1, 3, 224, 224))
        assert y.shape == (1,) and torch.isfinite(y).all() and f.shape == (1, 4096)


def test_pretrained_weights_load_from_local_file(tmp_path):
    ref = torchvision.models.vgg16(weights=None)
    path = tmp_path / "vgg16_imagenet.pth"
    torch.save(ref.state_dict(), path)
    model = build_model(ModelConfig(width=1.0, batch_norm=False, pretrained=str(path)))
    sd = model.vgg.state_dict()
    for k, v in ref.state_dict().items():
        if not k.startswith("classifier.6."):
            assert torch.equal(sd[k], v), k
    assert sd["classifier.6.weight"].shape == (1, 4096)
    # With the exposure input, ImageNet's fc7 fills every column of the widened fc7 but the exposure's.
    widened = build_model(ModelConfig(width=1.0, batch_norm=False, pretrained=str(path), exposure_input=True))
    w = widened.vgg.state_dict()["classifier.3.weight"]
    assert w.shape == (4096, 4097) and torch.equal(w[:, :4096], ref.state_dict()["classifier.3.weight"])
    del widened, w
    with pytest.raises(VelnetError, match="vgg16_bn"):
        build_model(ModelConfig(width=1.0, batch_norm=True, pretrained=str(path)))
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(VelnetError, match="not a readable"):
        build_model(ModelConfig(width=1.0, batch_norm=False, pretrained=str(bad)))
    with pytest.raises(VelnetError, match="width"):
        build_model(ModelConfig(width=0.5, pretrained=str(path)))
    with pytest.raises(VelnetError, match="not found"):
        build_model(ModelConfig(width=1.0, batch_norm=False, pretrained=str(tmp_path / "none.pth")))


def test_fc7_post_relu_is_relu_of_pre():
    torch.manual_seed(1)
    model = build_model(ModelConfig(width=0.125)).eval()
    x = torch.rand(3, 3, 48, 48)
    with torch.no_grad():
        pre = model.fc7(x, pre_relu=True)
        post = model.fc7(x)
    assert pre.shape == post.shape == (3, model.fc7_dim)
    assert (pre < 0).any(), "pre-ReLU fc7 should have negative values"
    assert torch.equal(post, torch.relu(pre))
    # The final layer reads exactly the post-ReLU fc7 (dropout is off in eval).
    with torch.no_grad():
        assert torch.allclose(model.vgg.classifier[6](post).squeeze(1), model(x), atol=1e-6)


def test_euclidean_loss_formula():
    pred, y = torch.randn(7), torch.randn(7)
    assert euclidean_loss(pred, y).item() == pytest.approx(((pred - y) ** 2).sum().item() / (2 * 7), rel=1e-6)
    p2, y2 = torch.randn(5, 3), torch.randn(5, 3)
    assert euclidean_loss(p2, y2).item() == pytest.approx(((p2 - y2) ** 2).sum().item() / 10, rel=1e-6)


@pytest.mark.parametrize("width", [0.0625, 0.125])
def test_exposure_input_variant(width):
    """With the exposure input: fc7 takes one more column, every parameter learns, the output depends on it."""
    torch.manual_seed(0)
    model = build_model(ModelConfig(width=width, batch_norm=False, exposure_input=True))
    x, e = torch.rand(3, 3, 32, 32), torch.tensor([0.004, 0.012, 0.036])
    fc7 = model.vgg.classifier[3]
    assert fc7.in_features == model.vgg.classifier[0].out_features + 1
    y = model(x, e)
    assert y.shape == (3,) and torch.isfinite(y).all()
    euclidean_loss(y, torch.randn(3)).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert fc7.weight.grad[:, -1].abs().sum() > 0  # the exposure column itself gets a gradient
    model.eval()
    with torch.no_grad():
        assert not torch.equal(model(x, e), model(x, e * 3))
        assert model.fc7(x, exposure_s=e).shape == (3, model.fc7_dim)
    with pytest.raises(VelnetError, match="exposure time as a second input"):
        model(x)
    with pytest.raises(VelnetError, match="positive"):
        model(x, torch.tensor([0.01, 0.0, 0.01]))
    with pytest.raises(VelnetError, match="2 values for 3 images"):
        model(x, e[:2])



@pytest.mark.parametrize("width", [0.0625, 0.25])
def test_one_output_per_target(width):
    """Six targets: a (N, 6) output, per-target normalisation buffers, every parameter learns."""
    torch.manual_seed(0)
    model = build_model(ModelConfig(width=width, batch_norm=False), n_outputs=6)
    assert model.vgg.classifier[6].out_features == 6 and model.target_mean.shape == (6,)
    x = torch.rand(2, 3, 32, 32)
    y = model(x)
    assert y.shape == (2, 6) and torch.isfinite(y).all()
    euclidean_loss(y, torch.randn(2, 6)).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert model.to_mps(torch.zeros(2, 6)).shape == (2, 6)


@pytest.mark.parametrize("width", [0.0625, 0.125, 1.0])
def test_the_dilated_variant_keeps_vgg16s_weights_and_sizes(width):
    """model.dilation dilates the second conv of blocks 1 and 2 only: same weights, same output size, a wider field."""
    torch.manual_seed(0)
    plain, dil = build_model(ModelConfig(width=width)), build_model(ModelConfig(width=width, dilation=4))
    assert [p.shape for p in plain.parameters()] == [p.shape for p in dil.parameters()]
    convs = [m for m in dil.vgg.features if isinstance(m, torch.nn.Conv2d)]
    assert [c.dilation[0] for c in convs] == [1, 4, 1, 4] + [1] * 9 and convs[1].padding == (4, 4)
    if width < 1.0:
        x = torch.rand(2, 3, 48, 48)
        y = dil(x)
        assert y.shape == (2,) and torch.isfinite(y).all()
        euclidean_loss(y, torch.randn(2)).backward()
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in dil.parameters())
        # a pixel 10 px from the centre reaches block 2's output only through the dilated convs' wider field
        x = torch.rand(1, 3, 48, 48, requires_grad=True)
        plain.eval(), dil.eval()
        for m, reach in ((plain, False), (dil, True)):
            out = m.block_outputs(x)[0][0, :, 12, 12].sum()  # block 1's output at (24, 24) of the input
            (g,) = torch.autograd.grad(out, x)
            assert bool(g[0, :, 24, 30].abs().sum() > 0) == reach


@pytest.mark.parametrize("width", [0.0625, 0.125])
def test_the_depth_input_variant_takes_a_fourth_channel(width):
    torch.manual_seed(0)
    model = build_model(ModelConfig(width=width, depth_input=True))
    x = torch.rand(3, 4, 48, 48)
    y = model(x)
    assert y.shape == (3,) and torch.isfinite(y).all()
    euclidean_loss(y, torch.randn(3)).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert model.vgg.features[0].in_channels == 4
    with pytest.raises(RuntimeError):
        model(torch.rand(1, 3, 48, 48))  # three channels are not its input
    from data_tools.config import ConfigError

    with pytest.raises(ConfigError, match="depth_input"):
        ModelConfig(depth_input=True, head="motion_field").validate()


@pytest.mark.parametrize("head", ["regression", "motion_field"])
def test_the_row_time_variant_reads_which_row_a_pattern_is_on(head):
    """The row-time channel is the model's own (the input stays RGB) and breaks the convolutions' vertical
    translation equivariance: one pattern on two rows gives two answers at the border-free centre of block 1."""
    from data_tools.config import ConfigError
    from velnet.model import ROW_TIME_STD

    torch.manual_seed(0)
    cfg = ModelConfig(width=0.0625, head=head, row_time_input=True)
    model = build_model(cfg)
    assert model.vgg.features[0].in_channels == 4
    x = torch.rand(2, 3, 64, 64)
    y = model(x, torch.full((2,), 0.02)) if head == "motion_field" else model(x)
    assert torch.isfinite(y).all()
    (y.pow(2).sum() if head == "motion_field" else euclidean_loss(y, torch.randn(2))).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    rows = model.normalize(torch.zeros(1, 3, 8, 2))[0, 3, :, 0] * ROW_TIME_STD
    assert torch.allclose(rows, (torch.arange(8) + 0.5) / 8 - 0.5)
    flat = torch.full((1, 3, 64, 64), 0.5)
    with torch.no_grad():
        out = model.block_outputs(flat)[0][0]  # block 1 (1/2): no border within 2 px of rows 8..24
        assert not torch.allclose(out[:, 8, 16], out[:, 24, 16])
        plain = build_model(ModelConfig(width=0.0625, head=head)).block_outputs(flat)[0][0]
        assert torch.allclose(plain[:, 8, 16], plain[:, 24, 16])  # without it a flat frame is the same on every row
    with pytest.raises(ConfigError, match="row_time_input"):
        ModelConfig(row_time_input=True, pretrained="vgg16.pth").validate()


def test_the_depth_code_is_monotone_and_the_sky_is_zero():
    from velnet.data import depth_code

    z = torch.tensor([0.5, 1.0, 2.0, 10.0, 50.0, float("inf")]).view(1, 1, 1, 6)
    c = depth_code(z).flatten()
    assert c[0] == 1.0 and c[1] == 1.0 and c[-1] == 0.0 and bool((c[1:].diff() < 0).all())
    assert float(c[4]) == pytest.approx(50 ** -0.5)

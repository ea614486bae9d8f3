"""Tests of the motion-field network: shapes, gradients, losses, dense targets, training, predict and the track."""

import numpy as np
import pytest
import torch

from data_tools.presets import preset_config
from data_tools.render import render_dataset
from velnet.checkpoint import model_from_checkpoint
from velnet.cli import main
from velnet.config import EGO_TARGETS, ModelConfig, config_to_dict, load_config
from velnet.ego_solve import align_sign, doubled, undouble
from velnet.ego_track import EGO_TRACK_COLUMNS
from velnet.errors import VelnetError
from velnet.field_losses import sign_invariant_field_loss
from velnet.motion_field import MotionFieldNet, dense_targets, mirror_dense


@pytest.mark.parametrize("width,sign_invariant,decoder", [(0.125, False, "pyramid"), (0.25, False, "pyramid"),
                                                           (0.125, True, "pyramid"), (0.125, False, "unet"),
                                                           (0.25, True, "unet")])
def test_shapes_no_nan_and_every_parameter_gets_a_gradient(width, sign_invariant, decoder):
    torch.manual_seed(0)
    cfg = ModelConfig(width=width, head="motion_field", sign_invariant=sign_invariant, decoder=decoder)
    net = MotionFieldNet(cfg)
    assert bool(net.doubled_angle) == sign_invariant  # the lifted solve of the field's lines
    x = torch.rand(2, 3, 64, 64)
    field, log_depth = net.dense(x)
    side = 64 // cfg.dense_stride  # 16 cells a side for the pyramid, 32 for the U-Net
    assert side == {"pyramid": 16, "unet": 32}[decoder]
    assert field.shape == (2, 2, side, side) and log_depth.shape == (2, 1, side, side)
    assert torch.isfinite(field).all() and torch.isfinite(log_depth).all()
    out = net(x, torch.full((2,), 0.02))
    assert out.shape == (2, 6) and torch.isfinite(out).all()
    (out.pow(2).sum() + field.abs().mean() + log_depth.abs().mean()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing
    with pytest.raises(VelnetError, match="exposure"):
        net.head(net.trunk(x))


def test_a_state_dict_from_before_the_row_timing_loads_as_a_global_shutter():
    net = MotionFieldNet(ModelConfig(width=0.125, head="motion_field"))
    net.readout_s.fill_(0.09)
    old = {k: v for k, v in net.state_dict().items() if k != "readout_s"}
    fresh = MotionFieldNet(ModelConfig(width=0.125, head="motion_field"))
    fresh.readout_s.fill_(0.5)
    fresh.load_state_dict(old)
    assert float(fresh.readout_s) == 0.0
    fresh.load_state_dict(net.state_dict())
    assert float(fresh.readout_s) == pytest.approx(0.09)


def test_a_state_dict_from_before_the_posterior_solves_by_least_squares():
    torch.manual_seed(0)
    net = MotionFieldNet(ModelConfig(width=0.125, head="motion_field", sign_invariant=True))
    net.target_std.copy_(torch.tensor([0.3, 0.3, 1.2, 50.0, 50.0, 40.0]))
    new = ("posterior_solve", "axis_var_scale", "prior_cov")
    old = {k: v for k, v in net.state_dict().items() if k not in new and not k.startswith("variance.")}
    fresh = MotionFieldNet(ModelConfig(width=0.125, head="motion_field", sign_invariant=True))
    fresh.load_state_dict(old)
    assert int(fresh.posterior_solve) == 0
    torch.testing.assert_close(fresh.prior_cov, torch.diag(net.target_std ** 2))
    fresh.eval()
    x, e = torch.rand(2, 3, 64, 64), torch.full((2,), 0.03)
    with torch.no_grad():
        dense = fresh.trunk(x)
        torch.testing.assert_close(fresh.solve(dense, e), fresh._least_squares(dense, e))
        assert not torch.equal(fresh.solve(dense, e), net.solve(dense, e))  # the posterior's answer is another


def test_a_still_frame_gets_the_models_prior_and_the_variance_head_moves_nothing_else():
    torch.manual_seed(0)
    net = MotionFieldNet(ModelConfig(width=0.125, head="motion_field", sign_invariant=True)).eval()
    net.target_mean.copy_(torch.tensor([0.1, 0.0, 1.0, 2.0, -1.0, 0.0]))
    net.prior_cov.copy_(torch.diag(torch.tensor([0.3, 0.3, 1.2, 50.0, 50.0, 40.0]) ** 2))
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        value, sd, observable = net.posterior(net.trunk(x), torch.zeros(2))
    assert not observable.any()
    torch.testing.assert_close(value, net.target_mean.expand(2, 6))
    torch.testing.assert_close(sd, net.prior_cov.diagonal().sqrt().expand(2, 6))
    # The variance head's likelihood trains the variance head alone: the features it reads are detached.
    from velnet.field_losses import field_variance_loss

    net.train()
    dense = net.trunk(x)
    field_variance_loss(dense[:, 3:4], torch.rand(2, 2, 16, 16)).backward()
    moved = {n.split(".")[0] for n, p in net.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert moved == {"variance"}


def test_the_field_variance_loss_is_least_at_the_expected_squared_error():
    from velnet.field_losses import field_variance_loss

    sq = torch.rand(3, 2, 8, 8) * 4
    best = sq.mean(dim=1, keepdim=True).log()  # each pixel's mean over the two components
    s = best.clone().requires_grad_(True)
    field_variance_loss(s, sq).backward()
    assert s.grad.abs().max() < 1e-6
    assert field_variance_loss(best + 0.3, sq) > field_variance_loss(best, sq)
    assert field_variance_loss(best - 0.3, sq) > field_variance_loss(best, sq)


def test_field_loss_and_scoring_are_sign_invariant():
    f = torch.randn(3, 2, 4, 4)
    assert sign_invariant_field_loss(-f, f) == 0 and sign_invariant_field_loss(f, f) == 0
    assert sign_invariant_field_loss(torch.zeros_like(f), f) > 0
    g = doubled(f)
    torch.testing.assert_close(doubled(-f), g)
    torch.testing.assert_close(g.norm(dim=1), f.norm(dim=1))  # |g| = |f|, the angle doubled
    back = undouble(g)
    assert (back[:, 0] >= 0).all()
    torch.testing.assert_close(torch.minimum((back - f).abs().amax(1), (back + f).abs().amax(1)),
                               torch.zeros(3, 4, 4), atol=1e-5, rtol=0)
    t = torch.randn(3, 6)
    assert torch.equal(align_sign(-t, t), t) and torch.equal(align_sign(t, t), t)


def test_the_decoder_is_checked_by_name_and_head():
    with pytest.raises(Exception, match="model.decoder: one of pyramid, unet"):
        load_config(None, ['model.head="motion_field"', 'model.decoder="fpn"'])
    with pytest.raises(Exception, match="model.decoder: 'unet' is a motion_field model's decoder"):
        load_config(None, ['model.decoder="unet"'])
    # The pyramid is the default and is left out of a model's cache key, so runs made before the key keep theirs.
    from velnet.config import model_dict

    assert "decoder" not in model_dict(ModelConfig(head="motion_field"))
    assert model_dict(ModelConfig(head="motion_field", decoder="unet"))["decoder"] == "unet"


def test_dense_targets_pool_the_field_and_mirror_it():
    labels = torch.zeros(1, 3, 8, 8)
    labels[0, 0] = torch.arange(8.0)[None].expand(8, 8)  # du grows to the right
    labels[0, 2] = 4.0
    labels[0, 2, :3] = float("inf")  # sky on the top three rows: a quarter of the top cells at a finite depth
    labels[0, 2, 7, :4] = 2.0  # a near point in the bottom-left cell
    d = dense_targets(labels, (8, 8))
    assert d.shape == (1, 3, 2, 2)
    np.testing.assert_allclose(d[0, 0].numpy(), [[1.5, 5.5], [1.5, 5.5]])
    np.testing.assert_allclose(d[0, 2, 1, 1].numpy(), np.log(4.0), rtol=1e-6)
    # A cell's depth is its mean inverse depth's: the sky at 1/Z = 0 and the near point weigh as the field does.
    np.testing.assert_allclose(d[0, 2, 0, 0].numpy(), -np.log(0.25 / 4.0), rtol=1e-6)
    np.testing.assert_allclose(d[0, 2, 1, 0].numpy(), -np.log((12 / 4.0 + 4 / 2.0) / 16), rtol=1e-6)
    m = mirror_dense(d, torch.tensor([True]))
    np.testing.assert_allclose(m[0, 0].numpy(), [[-5.5, -1.5], [-5.5, -1.5]])
    # At the U-Net's stride 2 each cell pools 2x2 px: the field's columns 0.5, 2.5, 4.5, 6.5.
    d2 = dense_targets(labels, (8, 8), stride=2)
    assert d2.shape == (1, 3, 4, 4)
    np.testing.assert_allclose(d2[0, 0, 3].numpy(), [0.5, 2.5, 4.5, 6.5])


def test_a_motion_field_model_trains_checkpoints_and_predicts(tmp_path, capsys):
    from velnet.train import train

    data = tmp_path / "hh"
    render_dataset(preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 8, "frames_per_sequence": 3,
                                              "motion_labels": True, "seed": 2, "readout_s": 0.03}), data,
                   progress=False)
    targets = "[" + ", ".join(f'"{t}"' for t in EGO_TARGETS) + "]"
    cfg = load_config(None, ["train.epochs=1", "train.batch_size=4", "model.width=0.125", "data.image_width=32",
                             "data.image_height=32", "train.precision=fp32", "train.channels_last=false",
                             "train.threads=1", 'model.head="motion_field"', "model.sign_invariant=true",
                             f"data.target={targets}", f'data.path="{data}"', f'train.out_dir="{tmp_path}"',
                             'train.name="mf"'])
    summary = train(cfg, progress=False)
    assert set(summary["targets"]) == set(EGO_TARGETS)
    model, _ = model_from_checkpoint(tmp_path / "mf" / "best.pt")
    assert isinstance(model, MotionFieldNet) and model.cfg.sign_invariant
    assert float(model.focal_px) == pytest.approx(16 / np.tan(np.radians(40)), rel=1e-6)
    assert float(model.readout_s) == pytest.approx(0.03)  # the data's rolling shutter, for the solve
    img = sorted((data / "images").glob("*.png"))[0]
    assert main(["predict", str(img), "--checkpoint", str(tmp_path / "mf" / "best.pt"), "--json",
                 "--exposure-s", "0.02", "--explain", str(tmp_path / "field.png")]) == 0
    out = capsys.readouterr().out
    assert all(t in out for t in EGO_TARGETS)
    # The posterior solve: each axis says whether the frame narrowed the prior; the interval is scaled by the
    # posterior's standard deviation (the default for such a model), and the calibration says so.
    import json

    assert main(["predict", str(img), "--checkpoint", str(tmp_path / "mf" / "best.pt"), "--json",
                 "--exposure-s", "0.02", "--coverage", "0.5"]) == 0  # its 3 validation frames allow 50 %
    rec = json.loads(capsys.readouterr().out)[0]
    assert all(isinstance(rec[f"{t}_observable"], bool) for t in EGO_TARGETS)
    assert all(rec[f"{t}_lo"] <= rec[t] <= rec[f"{t}_hi"] for t in EGO_TARGETS)
    ckpt = torch.load(tmp_path / "mf" / "best.pt", weights_only=True)
    cal = ckpt["calibration"]
    assert cal["posterior_residuals"].shape[1] == 6 and (cal["axis_var_scale"] > 0).all()
    torch.testing.assert_close(model.axis_var_scale.double(), cal["axis_var_scale"])
    import pandas as pd

    assert "val_dense_loss" in pd.read_csv(tmp_path / "mf" / "metrics.csv")  # what its best epoch is chosen by
    assert "posterior" in summary["intervals"]["targets"]["vx_mps"]
    assert set(summary["intervals"]["observable_share"]) == set(EGO_TARGETS)
    from PIL import Image

    with Image.open(tmp_path / "field.png") as im:  # frame, field and depth, 4x
        assert im.size == (3 * 32 * 4, 32 * 4)
        panels = np.asarray(im.convert("RGB")).reshape(128, 3, 128, 3)
    assert panels[:, 1].std() > 0 and panels[:, 2].std() > 0
    # The clip's track: six velocities, intervals, the sign from the previous frame (none for the first frame).
    assert main(["predict", str(data / "images"), "--checkpoint", str(tmp_path / "mf" / "best.pt"), "--exposure-s",
                 "0.02", "--out", str(tmp_path / "track.csv"), "--plot", str(tmp_path / "track.png"), "--quiet"]) == 0
    track = pd.read_csv(tmp_path / "track.csv")
    assert list(track.columns) == list(EGO_TRACK_COLUMNS) and len(track) == 24
    assert track[[f"{t}_observable" for t in EGO_TARGETS]].isin([True, False]).all().all()
    assert track.sign.iloc[0] == "unresolved" and set(track.sign) <= {"neighbour", "unresolved"}
    assert np.isfinite(track[list(EGO_TARGETS)].to_numpy()).all() and (tmp_path / "track.png").stat().st_size > 0
    assert main(["predict", str(data / "images"), "--checkpoint", str(tmp_path / "mf" / "best.pt"), "--quiet"]) == 2
    assert "--exposure-s" in capsys.readouterr().err
    # The motion-field head's targets are the six ego-velocities by default; any other is refused with the key.
    assert load_config(None, ['model.head="motion_field"']).data.targets == EGO_TARGETS
    with pytest.raises(Exception, match="data.target"):
        load_config(None, ['model.head="motion_field"', 'data.target="speed_mps"'])


def _tiny_handheld(tmp_path, seed: int) -> list[str]:
    """Overrides training a tiny global-shutter motion-field model on a 32 px hand-held render made in tmp_path/hh."""
    data = tmp_path / "hh"
    render_dataset(preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 6, "frames_per_sequence": 2,
                                              "motion_labels": True, "seed": seed}), data, progress=False)
    targets = "[" + ", ".join(f'"{t}"' for t in EGO_TARGETS) + "]"
    return ["train.epochs=1", "train.batch_size=4", "model.width=0.125", "data.image_width=32",
            "data.image_height=32", "train.precision=fp32", "train.channels_last=false", "train.threads=1",
            'model.head="motion_field"', "model.sign_invariant=true", f"data.target={targets}", f'data.path="{data}"',
            f'train.out_dir="{tmp_path}"']


def test_a_unet_model_trains_at_its_stride_and_its_checkpoint_rebuilds_it(tmp_path):
    from velnet.train import train

    cfg = load_config(None, _tiny_handheld(tmp_path, 3) + ['model.decoder="unet"', 'train.name="unet"'])
    summary = train(cfg, progress=False)
    assert set(summary["targets"]) == set(EGO_TARGETS)
    model, mcfg = model_from_checkpoint(tmp_path / "unet" / "best.pt")
    assert mcfg.model.decoder == "unet" and hasattr(model, "unet") and not hasattr(model, "lateral")
    with torch.no_grad():
        field, _ = model.dense(torch.rand(1, 3, 32, 32))
        out = model(torch.rand(1, 3, 32, 32), torch.full((1,), 0.02))
    assert field.shape == (1, 2, 16, 16) and torch.isfinite(out).all()


def test_a_sign_invariant_loss_is_the_lesser_of_both_signs():
    from velnet.field_losses import velocity_loss

    mean, std = torch.tensor([1.0, -2.0]), torch.tensor([2.0, 0.5])
    y_units = torch.tensor([[3.0, -1.0]])
    y = (y_units - mean) / std
    flipped = (-y_units - mean) / std  # the negated velocity, normalised
    assert velocity_loss(flipped, y, mean, std, signed=False) < 1e-9
    assert velocity_loss(flipped, y, mean, std, signed=True) > 1.0


def test_the_solve_loss_trains_the_field_and_depth_but_not_the_variance_head():
    from velnet.field_losses import solve_loss

    torch.manual_seed(0)
    net = MotionFieldNet(ModelConfig(width=0.125, head="motion_field", sign_invariant=True))
    net.focal_px.fill_(40.0)
    net.input_wh.copy_(torch.tensor([64.0, 64.0]))
    net.target_std.fill_(1.0)
    net.prior_cov.copy_(torch.eye(6))
    dense = net.trunk(torch.rand(3, 3, 64, 64))
    loss = solve_loss(net, dense, torch.randn(3, 6), torch.full((3,), 0.02), signed=False)
    assert torch.isfinite(loss) and loss > 0
    loss.backward()
    grads = {n: p.grad for n, p in net.named_parameters()}
    variance = [n for n in grads if n.startswith("variance.")]
    assert variance and all(grads[n] is None or not grads[n].any() for n in variance)
    moved = [n for n, g in grads.items() if n not in variance and g is not None and g.abs().sum() > 0]
    assert any(n.startswith("vgg.features.") for n in moved)  # through the solve to the VGG blocks
    # Through the posterior, an axis whose frame estimate is scaled to no weight answers the prior's mean: the loss
    # is the prior's (0 in normalised units, target_mean being the prior's mean; 0 here, so both signs agree),
    # whatever the field.
    net.zero_grad()
    net.axis_var_scale.fill_(1e12)
    y = torch.randn(3, 6)
    loss = solve_loss(net, net.trunk(torch.rand(3, 3, 64, 64)), y, torch.full((3,), 0.02), False, "posterior")
    torch.testing.assert_close(loss, 0.5 * y.pow(2).sum(1).mean(), rtol=1e-4, atol=1e-6)
    with pytest.raises(Exception, match="train.velocity_solve"):
        load_config(None, ['model.head="motion_field"', 'train.velocity_solve="oracle"'])


def test_a_second_stage_starts_from_a_checkpoint_and_trains_through_the_solve(tmp_path):
    import pandas as pd

    from velnet.train import train

    base = _tiny_handheld(tmp_path, 4)
    train(load_config(None, base + ['train.name="one"']), progress=False)
    first = torch.load(tmp_path / "one" / "best.pt", weights_only=True)["model"]
    stage = base + ['train.name="two"', f'train.init_from="{tmp_path / "one" / "best.pt"}"', "train.velocity_weight=2",
                    "train.sign_contrast_weight=1", "train.lr=1e-9"]
    train(load_config(None, stage), progress=False)
    second = torch.load(tmp_path / "two" / "best.pt", weights_only=True)["model"]
    # At a vanishing learning rate the second stage's weights are the first's: it started from them.
    w = "vgg.features.0.weight"
    torch.testing.assert_close(second[w], first[w], atol=1e-6, rtol=0)
    torch.testing.assert_close(second["target_mean"], first["target_mean"])
    rows = pd.read_csv(tmp_path / "two" / "metrics.csv")
    assert np.isfinite(rows.val_solve_loss).all() and (rows.val_solve_loss > 0).all()
    assert np.isfinite(rows.val_contrast_loss).all() and (rows.val_contrast_loss > 0).all()
    keys = config_to_dict(load_config(None, base))["train"]
    assert "velocity_weight" not in keys and "init_from" not in keys  # left out of cache keys at their defaults
    assert config_to_dict(load_config(None, stage))["train"]["velocity_weight"] == 2.0
    with pytest.raises(VelnetError, match="train.init_from: no checkpoint"):
        train(load_config(None, base + ['train.name="three"', f'train.init_from="{tmp_path / "none.pt"}"']),
              progress=False)
    with pytest.raises(VelnetError, match=r"another config \(model.width\)"):
        train(load_config(None, base + ['train.name="four"', "model.width=0.25",
                                        f'train.init_from="{tmp_path / "one" / "best.pt"}"']), progress=False)
    with pytest.raises(Exception, match="train.velocity_weight"):
        load_config(None, ["train.velocity_weight=1"])  # a regression head has no solve


def test_the_sign_contrast_loss_prefers_the_true_lines_to_the_travel_flipped_ones():
    from velnet.ego_solve import doubled
    from velnet.field_losses import sign_contrast_loss, travel_flipped

    net = MotionFieldNet(ModelConfig(width=0.125, head="motion_field", sign_invariant=True))
    net.focal_px.fill_(40.0)
    net.input_wh.copy_(torch.tensor([64.0, 64.0]))
    torch.manual_seed(1)
    field = torch.randn(2, 2, 16, 16) * 3
    dense = torch.cat([field, torch.full((2, 1, 16, 16), 1.0)], dim=1)  # 2.7 m away
    v, e = torch.tensor([[0.3, -0.2, 1.2], [0.0, 0.0, 1.0]]), torch.tensor([0.05, 0.08])
    flipped = travel_flipped(net, dense, v, e)
    # Flipping the travel of a flipped field gives the field back.
    torch.testing.assert_close(travel_flipped(net, flipped, -v, e), dense)
    pred_true = torch.cat([doubled(field), torch.zeros(2, 2, 16, 16)], dim=1).requires_grad_()
    pred_flip = torch.cat([doubled(flipped[:, :2]), torch.zeros(2, 2, 16, 16)], dim=1)
    at_true, at_flip = sign_contrast_loss(net, pred_true, dense, v, e), sign_contrast_loss(net, pred_flip, dense, v, e)
    assert at_true.item() == pytest.approx(float(torch.nn.functional.softplus(torch.tensor(-4.0))), rel=1e-3)
    assert float(at_flip) == pytest.approx(float(torch.nn.functional.softplus(torch.tensor(4.0))), rel=1e-3)
    at_true.backward()
    assert pred_true.grad[:, :2].abs().sum() > 0 and not pred_true.grad[:, 2:].any()  # the lines only
    still = torch.zeros(2, 3)  # no travel: nothing to contrast
    assert sign_contrast_loss(net, pred_true, dense, still, e).item() == 0.0
    with pytest.raises(Exception, match="train.sign_contrast_weight"):
        load_config(None, ['model.head="motion_field"', "train.sign_contrast_weight=1"])  # a signed model

import pytest
import torch

from mimicam.models.layers import NormalizationError
from mimicam.models.viewpoint_lstm import ViewpointLSTM


def make_batch(B=8, K=5, scale=(1.0, 1.0, 6.0, 6.0, 3.0), seed=0):
    g = torch.Generator().manual_seed(seed)
    s = torch.tensor(scale)
    shot = lambda *shape: (torch.rand(*shape, 5, generator=g) * 1.6 - 0.8) * s
    return {"shot_past": shot(B, K), "shot_desired": shot(B), "shot_next": shot(B)}


def test_shapes_and_attention():
    m = ViewpointLSTM()
    b = make_batch(B=3)
    out = m(b["shot_past"], b["shot_desired"])
    assert out.shape == (3, 5)
    pred = m.predict(b)
    assert pred["attention"].shape == (3, 5)
    assert torch.allclose(pred["attention"].sum(1), torch.ones(3), atol=1e-6)
    assert m.temporal_context == {"observation.shot": [-4, -3, -2, -1, 0, 1]}
    assert m.desired_offset_min == 15
    assert m.window_spec == {"unit": "shot_tuple", "history": 5, "min_window": 20}
    assert ViewpointLSTM(history=3, min_window=12).window_spec == {"unit": "shot_tuple", "history": 3, "min_window": 12}


def test_overfit_one_batch(overfit):
    b = make_batch()
    m = ViewpointLSTM(hidden_size=32)
    m.set_normalization(ViewpointLSTM.compute_normalization([b]))
    first, last = overfit(m, b, steps=300, lr=1e-2, optim="adamax")
    assert last <= 0.1 * first, (first, last)


def test_gradients(check_grads):
    m = ViewpointLSTM(hidden_size=64)
    check_grads(m, make_batch())


def test_script_matches_eager(check_script, tmp_path):
    b = make_batch(B=4)
    m = ViewpointLSTM()
    m.set_normalization(ViewpointLSTM.compute_normalization([b]))
    loaded = check_script(m, (b["shot_past"], b["shot_desired"]), tmp_path)
    att = loaded.attend(b["shot_past"], b["shot_desired"])[1]
    assert att.shape == (4, 5)


def test_normalization_statistics_and_equivariance():
    b = make_batch(B=16)
    stats = ViewpointLSTM.compute_normalization([b])
    allshots = torch.cat([b["shot_past"].reshape(-1, 5), b["shot_desired"], b["shot_next"]])
    expect = allshots.abs().amax(0)
    assert torch.allclose(stats["shot_scale"][2:], expect[2:])
    assert torch.equal(stats["shot_scale"][:2], torch.ones(2))
    m = ViewpointLSTM(hidden_size=16).eval()
    m.set_normalization(stats)
    # T_s in other units (x10) with a x10 scale buffer: identical screen part, x10 position part
    k = torch.tensor([1.0, 1.0, 10.0, 10.0, 10.0])
    y1 = m(b["shot_past"], b["shot_desired"])
    m.set_normalization({"shot_scale": stats["shot_scale"] * k})
    y2 = m(b["shot_past"] * k, b["shot_desired"] * k)
    assert torch.allclose(y2, y1 * k, atol=1e-5)
    assert not torch.allclose(m(b["shot_past"], b["shot_desired"]), y1, atol=1e-3)
    with pytest.raises(NormalizationError, match="shape"):
        m.set_normalization({"shot_scale": torch.ones(3)})
    with pytest.raises(NormalizationError, match="unknown"):
        m.set_normalization({"motion_std": torch.ones(5)})


def test_residual_predictor_starts_by_keeping_the_current_shot():
    """Untrained, the residual predictor (the default) gives the last past shot within a few per cent of
    the normalised range; the thesis' absolute output does not."""
    torch.manual_seed(0)
    past = torch.rand(4, 5, 5) * 2 - 1
    desired = torch.rand(4, 5) * 2 - 1
    res, absolute = ViewpointLSTM(hidden_size=32), ViewpointLSTM(hidden_size=32, residual=False)
    assert (res(past, desired) - past[:, -1]).abs().max() < 0.05
    assert (absolute(past, desired) - past[:, -1]).abs().max() > 0.3


def _moving_shots(B=64, K=5, seed=0):
    """Shots moving at a constant rate per tuple (a camera sweeping past its subject): the next shot is the
    last past one plus the same per-frame change."""
    g = torch.Generator().manual_seed(seed)
    start = (torch.rand(B, 1, 5, generator=g) * 2 - 1) * torch.tensor([0.5, 0.5, 20.0, 20.0, 3.0])
    rate = (torch.rand(B, 1, 5, generator=g) * 2 - 1) * torch.tensor([0.02, 0.02, 0.6, 0.6, 0.1])
    t = torch.arange(K + 16, dtype=torch.float32).view(1, -1, 1)
    shots = start + rate * t                                                   # (B, K + 16, 5)
    return {"shot_past": shots[:, :K], "shot_next": shots[:, K], "shot_desired": shots[:, -1]}


def test_step_scale_is_the_rms_change_per_frame():
    b = _moving_shots()
    stats = ViewpointLSTM.compute_normalization([b])
    rate = b["shot_next"] - b["shot_past"][:, -1]
    assert torch.allclose(stats["step_scale"], rate.pow(2).mean(0).sqrt(), rtol=1e-4)
    # the thesis' predictor ignores it (and does not save it); a step_norm one holds it
    m, s = ViewpointLSTM(hidden_size=8), ViewpointLSTM(hidden_size=8, step_norm=True)
    m.set_normalization(stats)
    s.set_normalization(stats)
    assert torch.equal(m.step_scale, torch.ones(5)) and "step_scale" not in m.state_dict()
    assert torch.allclose(s.step_scale, stats["step_scale"]) and "step_scale" in s.state_dict()
    with pytest.raises(ValueError, match="residual"):
        ViewpointLSTM(step_norm=True, residual=False)


def test_step_norm_learns_the_shot_change_the_thesis_units_hide(overfit):
    """On shots moving at constant rates, the same short training (150 steps) takes the step_norm predictor
    to a tenth of "keep the shot"'s camera-position error on new tuples, half the Eq. 4.3 one's."""
    train, test = _moving_shots(seed=0), _moving_shots(seed=1)
    keep = (test["shot_past"][:, -1, 2:] - test["shot_next"][:, 2:]).norm(dim=1).mean()
    errs = {}
    for step_norm in (False, True):
        torch.manual_seed(0)
        m = ViewpointLSTM(hidden_size=32, step_norm=step_norm)
        m.set_normalization(ViewpointLSTM.compute_normalization([train]))
        overfit(m, train, steps=150, lr=1e-3, optim="adamax")
        with torch.no_grad():
            pred = m(test["shot_past"], test["shot_desired"])
        errs[step_norm] = float((pred[:, 2:] - test["shot_next"][:, 2:]).norm(dim=1).mean() / keep)
    assert errs[True] < 0.12 and errs[True] < 0.6 * errs[False], errs


def test_step_norm_scripts(check_script, tmp_path):
    b = _moving_shots(B=4)
    m = ViewpointLSTM(hidden_size=16, step_norm=True)
    m.set_normalization(ViewpointLSTM.compute_normalization([b]))
    check_script(m, (b["shot_past"], b["shot_desired"]), tmp_path)


def test_norm_loss_is_the_mean_length_of_the_scored_errors():
    """loss=norm: the screen and position errors' lengths (in the step units), summed and averaged over the
    batch, as the evaluation scores them; mse is the thesis' squared error."""
    b = _moving_shots(B=6)
    stats = ViewpointLSTM.compute_normalization([b])
    torch.manual_seed(0)
    m = ViewpointLSTM(hidden_size=8, step_norm=True, loss="norm")
    m.set_normalization(stats)
    loss, _ = m.compute_loss(b)
    with torch.no_grad():
        e = (m(b["shot_past"], b["shot_desired"]) - b["shot_next"]) / m.step_scale
    assert torch.allclose(loss, (e[:, :2].norm(dim=1) + e[:, 2:].norm(dim=1)).mean(), rtol=1e-4)
    m.loss = "mse"
    assert torch.allclose(m.compute_loss(b)[0], e.square().mean(), rtol=1e-4)
    with pytest.raises(ValueError, match="loss"):
        ViewpointLSTM(loss="l1")

import math

import pytest
import torch
import torch.nn.functional as F

from mimicam.models.motion_predictor import (
    ConstantMotionBaseline,
    MotionPredictor,
    motion_errors,
    motion_loss_terms,
)


def motion(B, g):
    omega = torch.randn(B, 3, generator=g) * 0.3
    direction = F.normalize(torch.randn(B, 3, generator=g), dim=1)
    scale = torch.rand(B, 1, generator=g) * 0.5 + 0.1
    return torch.cat([omega, direction, scale], dim=1)


def make_batch(B=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    b = {"style_feature": torch.randn(B, 160, generator=g), "fg_embed": torch.randn(B, 64, generator=g).tanh(),
         "bg_embed": torch.randn(B, 128, generator=g).tanh(), "motion": motion(B, g), "motion_next": motion(B, g),
         "motion_prev": motion(B, g)}
    b.update(style_fg_embed=torch.randn(B, 64, generator=g).tanh(), style_bg_embed=torch.randn(B, 128, generator=g).tanh(),
             style_motion=motion(B, g), style_motion_next=motion(B, g), style_motion_prev=motion(B, g))
    return b


def inputs(b):
    return b["style_feature"], b["fg_embed"], b["bg_embed"], b["motion"], b["motion_prev"]


@pytest.mark.parametrize("kw", [{}, {"loss": "duan"}, {"style_context": "style", "residual": False},
                                {"motion_history": 1}])
def test_shapes_and_unit_direction(kw):
    m = MotionPredictor(**kw)
    out = m(*inputs(make_batch(B=5)))
    assert out.shape == (5, 7)
    assert torch.allclose(out[:, 3:6].norm(dim=1), torch.ones(5), atol=1e-5)
    assert m.context(*inputs(make_batch(B=5))[:3]).shape == (5, 64)
    assert m.temporal_context["action.camera_motion"] == [-1, 0, 1]
    assert m.temporal_context["observation.fg"] == list(range(-7, 1))


def test_window_spec_is_the_style_extractors_snippets():
    import mimicam.models.motion_predictor as mp
    from mimicam.models.style_extractor import StyleExtractor

    for cls in (MotionPredictor, ConstantMotionBaseline):
        spec = cls.window_spec
        assert spec["unit"] == "pair"
        assert {k: spec[k] for k in ("snippet_length", "snippet_stride")} == \
            {k: StyleExtractor.window_spec[k] for k in ("snippet_length", "snippet_stride")}
    assert not hasattr(mp, "match_snippets_dtw") and not hasattr(mp, "matched_index")  # no re-export


def test_loss_terms():
    b = make_batch()
    torch.manual_seed(0)
    proposed = MotionPredictor().eval()  # eval: no context dropout, so the terms compare exactly
    duan = MotionPredictor(loss="duan").eval()
    duan.load_state_dict(proposed.state_dict())
    lp, mp = proposed.compute_loss(b)
    ld, md = duan.compute_loss(b)
    assert "loss_style" not in md
    assert torch.allclose(ld, md["loss_content"])
    assert torch.allclose(lp, mp["loss_content"] + 0.7 * mp["loss_style"])
    assert torch.allclose(mp["loss_content"], md["loss_content"])
    # the style term uses the content context: style embeddings do not matter in that mode...
    b2 = dict(b, style_fg_embed=torch.zeros(16, 64), style_bg_embed=torch.zeros(16, 128))
    assert torch.allclose(proposed.compute_loss(b2)[0], lp)
    # ...but they do with style_context="style"
    own = MotionPredictor(style_context="style").eval()
    own.load_state_dict(proposed.state_dict())
    assert not torch.allclose(own.compute_loss(b2)[0], own.compute_loss(b)[0])
    with pytest.raises(ValueError, match="loss must be one of"):
        MotionPredictor(loss="bc")


def test_loss_in_units_of_the_one_step_change():
    """loss_units="delta": the content error per the one-step changes' std, the direction term per half their
    mean square; the thesis' units otherwise. Known answer on one pair, the prediction being the same."""
    b = {k: v[:1] for k, v in make_batch().items()}
    torch.manual_seed(0)
    thesis = MotionPredictor(loss="duan").eval()
    delta = MotionPredictor(loss="duan", loss_units="delta").eval()
    delta.load_state_dict(thesis.state_dict())
    stats = {"motion_mean": torch.zeros(7), "motion_std": torch.full((7,), 2.0),
             "delta_std": torch.tensor([0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.05])}
    thesis.set_normalization(stats)
    delta.set_normalization(stats)
    pred = thesis(*thesis.forward_inputs(b))
    assert torch.allclose(pred, delta(*delta.forward_inputs(b)))
    err, target = pred - b["motion_next"], b["motion_next"]
    cos = F.cosine_similarity(pred[:, 3:6], target[:, 3:6]).item()
    expect = (err[0, :3] / 0.1).pow(2).mean() + (1 - cos) * 2 / 0.04 + (err[0, 6] / 0.05) ** 2
    assert delta.compute_loss(b)[0].item() == pytest.approx(expect.item(), rel=1e-4)
    expect_thesis = (err[0, :3] / 2).pow(2).mean() + (1 - cos) + (err[0, 6] / 2) ** 2
    assert thesis.compute_loss(b)[0].item() == pytest.approx(expect_thesis.item(), rel=1e-4)
    with pytest.raises(ValueError, match="loss_units"):
        MotionPredictor(loss_units="metres")
    with pytest.raises(ValueError, match="motion_history"):
        MotionPredictor(motion_history=3)


def test_starts_near_constant_and_uses_history():
    """Residual mode starts within a hair of a_{t+1} = a_t; motion_history=2 reads a_t - a_{t-1}, 1 ignores it."""
    b = make_batch()
    m = MotionPredictor().eval()
    m.set_normalization(MotionPredictor.compute_normalization([b]))
    out = m(*inputs(b))
    assert (out[:, :3] - b["motion"][:, :3]).abs().max() < 0.05 * m.delta_std[:3].max()
    assert not torch.allclose(m(*inputs(dict(b, motion_prev=b["motion"]))), out)
    one = MotionPredictor(motion_history=1).eval()
    assert torch.equal(one(*inputs(dict(b, motion_prev=b["motion"]))), one(*inputs(b)))


def test_motion_errors_physical_units():
    target = torch.tensor([[0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.3]])
    pred = torch.tensor([[0.1, 0.3, -0.4, 0.0, 1.0, 0.0, 0.5]])
    loss, m = motion_errors(pred, target, torch.ones(7))
    assert m["err_omega"].item() == pytest.approx(0.5)
    assert m["err_dir"].item() == pytest.approx(math.pi / 2, abs=1e-5)
    assert m["err_scale"].item() == pytest.approx(0.2)
    assert loss.item() == pytest.approx(0.25 / 3 + 1.0 + 0.04, abs=1e-6)


def test_loss_terms_per_pair_in_the_loss_units():
    """The per-pair error in the loss' units (issue 15's 7-dim error): known answers, and its mean is the loss."""
    target = torch.tensor([[0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.2]])
    pred = torch.tensor([[0.1, 0.3, -0.4, 0.0, 1.0, 0.0, 0.5], [0.2, 0.0, 0.0, 0.0, 0.0, 2.0, 0.2]])
    std = torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5])
    terms, cos = motion_loss_terms(pred, target, std, dir_weight=2.0)
    assert terms.tolist() == pytest.approx([0.25 / 3 + 2.0 + 0.16, 0.04 / 3 + 0.0 + 0.0], abs=1e-6)
    assert cos.tolist() == pytest.approx([0.0, 1.0], abs=1e-6)
    assert motion_errors(pred, target, std, 2.0)[0].item() == pytest.approx(terms.mean().item(), abs=1e-6)


@pytest.mark.parametrize("kw", [{}, {"loss": "duan"}])
def test_overfit_one_batch(overfit, kw):
    b = make_batch(B=16)
    m = MotionPredictor(**kw)
    m.set_normalization(MotionPredictor.compute_normalization([b]))
    first, last = overfit(m, b, steps=300, lr=3e-3, optim="adamax")
    assert last <= 0.1 * first, (first, last)


@pytest.mark.parametrize("kw", [{}, {"style_context": "style", "residual": False}])
def test_gradients(check_grads, kw):
    check_grads(MotionPredictor(**kw), make_batch())


def test_script_matches_eager(check_script, tmp_path):
    b = make_batch(B=4)
    m = MotionPredictor()
    m.set_normalization(MotionPredictor.compute_normalization([b]))
    loaded = check_script(m, inputs(b), tmp_path)
    ctx = loaded.context(*inputs(b)[:3])
    assert torch.allclose(loaded.act(ctx, b["motion"], b["motion_prev"]), m(*inputs(b)), atol=1e-5)
    check_script(ConstantMotionBaseline(), inputs(b), tmp_path)


def test_normalization():
    b = make_batch()
    stats = MotionPredictor.compute_normalization([b])
    both = torch.cat([b["motion"], b["style_motion"]])
    assert torch.allclose(stats["motion_mean"], both.mean(0), atol=1e-5)
    assert torch.allclose(stats["motion_std"], both.std(0, unbiased=False), atol=1e-5)
    delta = torch.cat([b["motion_next"] - b["motion"], b["style_motion_next"] - b["style_motion"]])
    assert torch.allclose(stats["delta_std"], delta.std(0, unbiased=False), atol=1e-5)
    m = MotionPredictor().eval()
    torch.nn.init.normal_(m.action_net[-1].weight)  # a trained-looking last layer (init is near zero)
    y1 = m(*inputs(b))
    m.set_normalization(stats)
    y2 = m(*inputs(b))
    assert not torch.allclose(y1, y2, atol=1e-4)
    # residual mode: the ω / s corrections are in units of the one-step change std
    m.set_normalization({"delta_std": stats["delta_std"] * 2, "motion_std": stats["motion_std"]})
    d_small, d_big = y2 - b["motion"], m(*inputs(b)) - b["motion"]
    assert not torch.allclose(d_small[:, :3], d_big[:, :3], atol=1e-4)


def test_constant_baseline():
    b = make_batch()
    base = ConstantMotionBaseline()
    assert torch.equal(base(*inputs(b)), b["motion"])
    assert list(base.parameters()) == []
    base.set_normalization(MotionPredictor.compute_normalization([b]))
    _, metrics = base.compute_loss(b)
    _, expect = motion_errors(b["motion"], b["motion_next"], base.motion_std)
    assert torch.allclose(metrics["err_dir"], expect["err_dir"])
    assert metrics["err_omega"] > 0


def style_dynamics(n, seed):
    """Next motion depends on the style (through v) and the current motion: a constant guess is wrong.
    The "style snippet" is another snippet of the same style, as DTW matching would give."""
    g = torch.Generator().manual_seed(seed)
    vs = torch.randn(5, 160, generator=torch.Generator().manual_seed(99))  # one style feature per style
    drift = torch.randn(5, 7, generator=torch.Generator().manual_seed(98)) * 0.2
    s = torch.randint(0, 5, (n,), generator=g)

    def step(cur):
        nxt = cur.clone()
        nxt[:, :3] = 0.7 * cur[:, :3] + drift[s, :3]
        nxt[:, 3:6] = F.normalize(cur[:, 3:6] + drift[s, 3:6] * 3, dim=1)
        nxt[:, 6] = cur[:, 6] + drift[s, 6] * 0.3
        return nxt

    cur, cur_s = motion(n, g), motion(n, g)
    prev, prev_s = cur + 0.05 * torch.randn(n, 7, generator=g), cur_s + 0.05 * torch.randn(n, 7, generator=g)
    fg = lambda: torch.randn(n, 64, generator=g).tanh()
    bg = lambda: torch.randn(n, 128, generator=g).tanh()
    return {"style_feature": vs[s] + 0.1 * torch.randn(n, 160, generator=g), "fg_embed": fg(), "bg_embed": bg(),
            "motion": cur, "motion_next": step(cur), "motion_prev": prev, "style_fg_embed": fg(),
            "style_bg_embed": bg(), "style_motion": cur_s, "style_motion_next": step(cur_s), "style_motion_prev": prev_s}


@pytest.mark.parametrize("kw", [{}, {"loss": "duan"}])
def test_beats_constant_motion_on_held_out(kw):
    train, test = style_dynamics(512, 0), style_dynamics(256, 1)
    m = MotionPredictor(**kw)
    m.set_normalization(MotionPredictor.compute_normalization([train]))
    opt = torch.optim.Adamax(m.parameters(), lr=3e-3)
    for i in range(400):
        idx = torch.randint(0, 512, (64,), generator=torch.Generator().manual_seed(i))
        loss, _ = m.compute_loss({k: v[idx] for k, v in train.items()})
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    with torch.no_grad():
        _, learned = m.compute_loss(test)
        _, const = ConstantMotionBaseline().compute_loss(test)
    for k in ("err_omega", "err_dir", "err_scale"):
        assert learned[k] < 0.5 * const[k], (k, float(learned[k]), float(const[k]))


def test_history_perturbation_is_training_only_and_keeps_label_shape():
    import torch

    from mimicam.models.motion_predictor import MotionPredictor

    torch.manual_seed(0)
    m = MotionPredictor(history_noise=1.0, history_dropout=1.0)
    motion = torch.cat([torch.randn(16, 3), torch.nn.functional.normalize(torch.randn(16, 3), dim=1),
                        torch.rand(16, 1)], 1)
    a, b = m.perturb_history(motion, motion.clone())
    assert torch.all(a[:, :3] == 0) and torch.all(b[:, :3] == 0)  # dropped to rest
    assert torch.allclose(a[:, 3:6].norm(dim=1), torch.ones(16))  # directions stay unit
    assert torch.equal(a[:, 6], motion[:, 6])  # the size is measured, never perturbed
    noisy = MotionPredictor(history_noise=1.0)
    a, b = noisy.perturb_history(motion, motion.clone())
    assert not torch.allclose(a[:, :3], motion[:, :3]) and torch.allclose(a, b)  # shifted together
    batch = {"style_feature": torch.zeros(16, 160), "fg_embed": torch.zeros(16, 64), "bg_embed": torch.zeros(16, 128),
             "motion": motion, "motion_prev": motion, "motion_next": motion}
    noisy.eval()
    assert torch.equal(noisy.predict(batch)["motion_next"], MotionPredictor.forward(noisy, *noisy.forward_inputs(batch)))


def test_demo_motion_is_read_and_optional():
    """With `demo_motion` the action network reads the matched demo snippet's motion a^s_t: where the
    content's history is rest (history dropout) and the next motion is the demo's, it learns that, which
    the predictor without it cannot; the exported forward takes the argument as optional."""
    g = torch.Generator().manual_seed(0)
    n = 512
    demo = motion(n, g)
    b = {"style_feature": torch.zeros(n, 160), "fg_embed": torch.zeros(n, 64), "bg_embed": torch.zeros(n, 128),
         "motion": motion(n, g), "motion_prev": motion(n, g), "motion_next": demo.clone(),
         "style_motion": demo, "style_motion_prev": demo, "style_motion_next": demo.clone()}
    errs = {}
    for on in (False, True):
        torch.manual_seed(0)
        m = MotionPredictor(demo_motion=on, history_dropout=1.0, context_dropout=0.0)
        m.set_normalization(MotionPredictor.compute_normalization([b]))
        opt = torch.optim.Adam(m.parameters(), lr=3e-3)
        for _ in range(300):
            loss, _ = m.compute_loss(b)
            opt.zero_grad()
            loss.backward()
            opt.step()
        m.eval()
        errs[on] = float(m.compute_loss(b)[1]["err_omega"])
        assert len(m.forward_inputs(b)) == 5 + int(on)
    assert errs[True] < 0.3 * errs[False], errs
    s = torch.jit.script(m)  # the demo_motion one: both call forms
    ins = inputs(b)
    assert torch.allclose(s(*ins, b["style_motion"]), m(*ins, b["style_motion"]), atol=1e-5)
    assert torch.allclose(s(*ins), m(*ins, b["motion"]), atol=1e-5)  # no demo motion: no gap to it


def test_unrolled_loss_feeds_the_predictors_own_motion_back():
    """unroll 2: the second decision's error is added, computed on the first prediction fed back (ω and
    direction) with the measured size; its window_spec asks the dataset for it, and it still scripts."""
    torch.manual_seed(0)
    m = MotionPredictor(demo_motion=True, unroll=2)
    assert m.window_spec["unroll"] == 2 and "unroll" not in MotionPredictor().window_spec
    B = 16
    motion = torch.cat([torch.randn(B, 3) * 0.1, torch.nn.functional.normalize(torch.randn(B, 3), dim=1),
                        torch.rand(B, 1)], 1)
    batch = {"style_feature": torch.randn(B, 160), "fg_embed": torch.randn(B, 64), "bg_embed": torch.randn(B, 128),
             "motion": motion, "motion_prev": motion, "motion_next": motion, "style_motion": motion,
             "style_motion_prev": motion, "style_motion_next": motion, "style_fg_embed": torch.randn(B, 64),
             "style_bg_embed": torch.randn(B, 128)}
    m.eval()
    one, metrics_one = m.compute_loss(batch)
    unrolled = dict(batch, unroll_fg_embed=torch.randn(B, 1, 64), unroll_bg_embed=torch.randn(B, 1, 128),
                    unroll_demo_motion=motion[:, None], unroll_size=motion[:, None, 6], unroll_target=motion[:, None])
    two, metrics_two = m.compute_loss(unrolled)
    with torch.no_grad():
        pred = m(*m.forward_inputs(batch))
        fed = torch.cat([pred[:, :6], motion[:, 6:]], 1)
        ctx = m.context(batch["style_feature"], unrolled["unroll_fg_embed"][:, 0], unrolled["unroll_bg_embed"][:, 0])
        second = m.act(ctx, fed, motion, motion)
        want = motion_errors(second, motion, m.motion_std, m.dir_weight)[0]
    assert torch.isclose(two - one, want, atol=1e-6)
    assert torch.isclose(metrics_two["loss_content"], metrics_one["loss_content"])
    torch.jit.script(m)

import math

import numpy as np
import pytest
import torch

from mimicam.models.style_extractor import (
    StyleExtractor,
    clip_snippets,
    cut_snippets,
    snippet_last_frame,
    snippet_starts,
)

VARIANTS = {
    "fg_bg_att": {},
    "fg_bg": {"use_attention": False},
    "fg_only": {"use_bg": False, "use_attention": False, "video_hidden": 160},
    "bg_only": {"use_fg": False, "use_attention": False, "video_hidden": 160},
    "fg_bg_att_last": {"pooling": "last"},
    "fg_bg_att_box": {"fg_keep": [0, 1, 2, 3]},
    "fg_bg_att_snippet_norm": {"fg_frame": "snippet_turn", "pooling": "attention_norm"},
    "fg_bg_snippet": {"use_attention": False, "fg_frame": "snippet"},
}


def make_batch(B=5, S=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(B, S, dtype=torch.bool)
    mask[1, 4:] = False  # variable snippet counts, right padded
    mask[3, 2:] = False
    return {
        "fg_snippets": torch.rand(B, S, 8, 6, generator=g),
        "bg_snippets": torch.randn(B, S, 8, 128, generator=g) * 0.02,
        "snippet_mask": mask,
        "style": torch.arange(B) % 5,
    }


def make_structured_batch(B=10, S=6, seed=0):
    """Snippets with few degrees of freedom (linear in time, low-rank motion field) an auto-encoder can fit."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, 8).view(1, 1, 8, 1)
    fg = torch.rand(B, S, 1, 6, generator=g) + t * (torch.rand(B, S, 1, 6, generator=g) - 0.5)  # (B, S, 8, 6)
    basis = torch.randn(2, 128, generator=g)
    coef = torch.randn(B, S, 1, 2, generator=g) * (1 + t)  # (B, S, 8, 2)
    bg = 0.02 * coef @ basis  # (B, S, 8, 128)
    b = make_batch(B, S, seed)
    b.update(fg_snippets=fg, bg_snippets=bg)
    return b


def inputs(b):
    return b["fg_snippets"], b["bg_snippets"], b["snippet_mask"]


@pytest.mark.parametrize("name", list(VARIANTS))
def test_shapes(name):
    m = StyleExtractor(**VARIANTS[name])
    b = make_batch()
    assert m(*inputs(b)).shape == (5, 5)
    assert m.style_feature(*inputs(b)).shape == (5, 160)
    fg, bg = m.embed_snippets(b["fg_snippets"], b["bg_snippets"])
    use_fg, use_bg = VARIANTS[name].get("use_fg", True), VARIANTS[name].get("use_bg", True)
    assert fg.shape == (5, 6, 64 if use_fg else 0) and bg.shape == (5, 6, 128 if use_bg else 0)
    beta_fg, beta_bg = m.attention(*inputs(b))
    assert beta_fg.shape == (5, 6) and beta_bg.shape == (5, 6)
    assert (beta_fg[~b["snippet_mask"]] == 0).all() and (beta_bg[~b["snippet_mask"]] == 0).all()


@pytest.mark.parametrize("pooling", ["attention", "last", "attention_norm"])
def test_padding_does_not_change_the_feature(pooling):
    m = StyleExtractor(pooling=pooling).eval()
    b = make_batch()
    v = m.style_feature(*inputs(b))
    b2 = {k: t.clone() for k, t in b.items()}
    b2["fg_snippets"][1, 4:] = 5.0  # garbage in padded snippets
    b2["bg_snippets"][1, 4:] = -3.0
    assert torch.allclose(m.style_feature(*inputs(b2)), v, atol=1e-6)
    # and a video alone (no padding) gives the same feature as inside the padded batch
    alone = m.style_feature(b["fg_snippets"][1:2, :4], b["bg_snippets"][1:2, :4], b["snippet_mask"][1:2, :4])
    assert torch.allclose(alone, v[1:2], atol=1e-5)


def test_last_pooling_is_the_feature_lstm_at_the_last_real_snippet():
    m = StyleExtractor(pooling="last").eval()
    b = make_batch()
    fg_e, bg_e = m.embed_snippets(b["fg_snippets"], b["bg_snippets"])
    v = m.style_feature(*inputs(b))
    n = b["snippet_mask"].sum(1)  # 6, 4, 6, 2, 6 real snippets
    for i in range(5):
        c_fg, _ = m.fg_video.feature(fg_e[i:i + 1, :n[i]])
        c_bg, _ = m.bg_video.feature(bg_e[i:i + 1, :n[i]])
        assert torch.allclose(v[i], torch.cat([c_fg[0, -1], c_bg[0, -1]]), atol=1e-6)
    # the β gate still runs (and is penalised in the loss) but no longer weighs the feature
    mean = StyleExtractor(pooling="attention")
    mean.load_state_dict(m.state_dict())
    assert not torch.allclose(mean.eval().style_feature(*inputs(b)), v)
    with pytest.raises(ValueError, match="pooling"):
        StyleExtractor(pooling="max")


def test_fg_dims_left_out_do_not_reach_the_network():
    m = StyleExtractor(fg_keep=[0, 1, 2, 3]).eval()
    b = make_batch()
    other = dict(b, fg_snippets=b["fg_snippets"].clone())
    other["fg_snippets"][..., 4:] = torch.rand_like(other["fg_snippets"][..., 4:])  # another orientation
    assert torch.equal(m.style_feature(*inputs(b)), m.style_feature(*inputs(other)))
    other["fg_snippets"][..., 3] += 0.1  # the box height is seen
    assert not torch.equal(m.style_feature(*inputs(b)), m.style_feature(*inputs(other)))
    with pytest.raises(ValueError, match="fg_keep"):
        StyleExtractor(fg_keep=[6])


def test_framing_jitter_drifts_the_screen_position_alike_in_every_snippet_of_a_frame():
    from mimicam.models.style_extractor import SNIPPET_STRIDE

    m = StyleExtractor(framing_jitter=0.1)
    fg = torch.zeros(3, 4, 8, 6)
    out = m.jitter_framing(fg)
    assert torch.equal(out[..., 2:], fg[..., 2:]) and out[..., :2].abs().max() <= 0.2
    assert out[..., :2].abs().max() > 0.01
    # frame 4 is the 5th frame of snippet 0 and the 1st of snippet 1 (stride 4)
    assert torch.allclose(out[:, 0, SNIPPET_STRIDE, :2], out[:, 1, 0, :2])
    b = make_batch()
    m.eval()  # the loss jitters only in training
    torch.manual_seed(0)
    first = m.compute_loss(b)[0]
    torch.manual_seed(1)
    assert torch.equal(first, m.compute_loss(b)[0])


def test_no_attention_is_uniform_average():
    m = StyleExtractor(use_attention=False).eval()
    b = make_batch()
    beta_fg, _ = m.attention(*inputs(b))
    assert torch.equal(beta_fg, b["snippet_mask"].float())


@pytest.mark.parametrize("name", ["fg_bg_att", "fg_only"])
def test_overfit_one_batch(overfit, name):
    kw = dict(VARIANTS[name], fg_hidden=16, bg_hidden=16, video_hidden=16 if name == "fg_bg_att" else 32)
    m = StyleExtractor(**kw)
    b = make_structured_batch(B=10, S=4)
    m.set_normalization(m.compute_normalization([b]))
    first, last = overfit(m, b, steps=200, lr=3e-2)
    assert last <= 0.1 * first, (first, last)
    assert m.compute_loss(b)[1]["accuracy"] == 1.0


@pytest.mark.parametrize("name", list(VARIANTS))
def test_gradients(check_grads, name):
    check_grads(StyleExtractor(**VARIANTS[name]), make_batch())


@pytest.mark.parametrize("name", list(VARIANTS))
def test_script_matches_eager(check_script, tmp_path, name):
    b = make_batch()
    m = StyleExtractor(**VARIANTS[name])
    m.set_normalization(m.compute_normalization([b]))
    loaded = check_script(m, inputs(b), tmp_path)
    v, _, _, fg, _ = loaded.encode(*inputs(b))
    assert torch.allclose(v, m.style_feature(*inputs(b)), atol=1e-5)
    assert torch.allclose(loaded.embed_snippets(b["fg_snippets"], b["bg_snippets"])[0], fg)


def test_normalization():
    b = make_batch()
    stats = StyleExtractor(fg_frame="screen").compute_normalization([b])
    real = b["snippet_mask"]
    fg = b["fg_snippets"][real].reshape(-1, 6)
    assert torch.allclose(stats["fg_mean"], fg.mean(0), atol=1e-5)
    assert torch.allclose(stats["fg_std"], fg.std(0, unbiased=False), atol=1e-5)
    bg = b["bg_snippets"][real].reshape(-1, 2, 64)
    assert torch.allclose(stats["bg_scale"], bg.pow(2).mean((0, 2)).sqrt(), atol=1e-6)
    m = StyleExtractor(fg_frame="screen").eval()  # the frame-free units check; the snippet frames are tested below
    m.set_normalization(stats)
    y1 = m(*inputs(b))
    # inputs in other units with matching statistics -> the same logits
    m.set_normalization({"fg_mean": stats["fg_mean"] * 3 + 1, "fg_std": stats["fg_std"] * 3,
                         "bg_scale": stats["bg_scale"] * 10})
    y2 = m(b["fg_snippets"] * 3 + 1, b["bg_snippets"] * 10, b["snippet_mask"])
    assert torch.allclose(y1, y2, atol=1e-5)
    assert not torch.allclose(m(*inputs(b)), y1, atol=1e-4)
    # the snippet frames take their statistics in their own frame
    snip = StyleExtractor(fg_frame="snippet_turn")
    assert torch.allclose(snip.compute_normalization([b])["fg_mean"],
                          snip.fg_in_frame(b["fg_snippets"][real]).reshape(-1, 6).mean(0), atol=1e-5)


def test_snippet_starts():
    assert snippet_starts(8) == [0]
    assert snippet_starts(20) == [0, 4, 8, 12]
    assert snippet_starts(7) == []
    assert StyleExtractor.window_spec == {"unit": "episode", "snippet_length": 8, "snippet_stride": 4}


def test_cut_snippets_shape_and_stride():
    x = np.arange(30)[:, None].repeat(6, 1)
    s = cut_snippets(x)
    assert s.shape == (1 + (30 - 8) // 4, 8, 6)
    assert s[1, 0, 0] == 4 and s[-1, -1, 0] == 4 * (len(s) - 1) + 7
    assert [snippet_last_frame(i) for i in range(len(s))] == [int(s[i, -1, 0]) for i in range(len(s))]
    assert cut_snippets(x, 6, 3).shape == (1 + (30 - 6) // 3, 6, 6)
    with pytest.raises(ValueError, match="shorter than one snippet"):
        cut_snippets(x[:5])


@pytest.mark.parametrize("name", ["fg_bg_att", "bg_only"])
def test_embed_clip_is_the_network_on_the_clips_snippets(name):
    """The embedding step of the motion stage: numpy (T, 6), (T, 2, 8, 8) in, embeddings out."""
    m = StyleExtractor(**VARIANTS[name])
    rng = np.random.default_rng(0)
    fg, bg = rng.random((30, 6)), 0.02 * rng.standard_normal((30, 2, 8, 8))
    out = m.embed_clip(fg, bg)
    fg_s, bg_s = clip_snippets(fg, bg)
    assert fg_s.dtype == np.float32 and bg_s.shape == (6, 8, 128)
    fg_t, bg_t = torch.from_numpy(fg_s)[None], torch.from_numpy(bg_s)[None]
    with torch.no_grad():
        fe, be = m.embed_snippets(fg_t, bg_t)
        v = m.style_feature(fg_t, bg_t, torch.ones(1, 6, dtype=torch.bool))
    assert np.array_equal(out["fg"], fe[0].numpy()) and np.array_equal(out["bg"], be[0].numpy())
    assert np.array_equal(out["style"], v[0].numpy()) and out["style"].shape == (160,)
    assert out["fg"].shape == (6, 0 if name == "bg_only" else 64) and out["bg"].shape == (6, 128)
    assert not m.training


def style_videos(n, seed, S=6):
    """Toy videos whose FG / BG motion patterns differ per style (size trend, drift, rotation, field)."""
    g = torch.Generator().manual_seed(seed)
    style = torch.arange(n) % 5
    t = torch.arange(S * 8, dtype=torch.float32).view(1, -1) / (S * 8)  # (1, F)
    noise = lambda *s: 0.03 * torch.randn(*s, generator=g)
    cx = 0.5 + torch.where(style.view(-1, 1) == 0, t - 0.5, 0.0 * t) + noise(n, 1)  # fly-by: drifts across
    h = 0.3 + torch.where(style.view(-1, 1) == 1, 0.6 * t, 0.0 * t)  # fly-through: grows
    theta = torch.where(style.view(-1, 1) == 3, 6.0 * t, 0.0 * t) + noise(n, 1)  # orbiting: turns
    fg = torch.stack([cx.expand(-1, S * 8), 0.5 + 0 * t.expand(n, -1), 0.3 * h, h, theta.cos(), theta.sin()], -1)
    u = {0: 0.02, 1: 0.0, 2: 0.0, 3: 0.03, 4: -0.01}
    v = {0: 0.0, 1: 0.01, 2: -0.01, 3: 0.0, 4: 0.0}
    bg = torch.stack([torch.cat([torch.full((S * 8, 64), u[int(k)]), torch.full((S * 8, 64), v[int(k)])], 1)
                      for k in style])  # (n, F, 128)
    fg, bg = fg + noise(*fg.shape), bg + noise(*bg.shape) * 0.3
    # snippets of 8 with stride 4 from F = 8 S frames (the last S - 1 are kept; right padding not needed)
    starts = list(range(0, S * 8 - 7, 4))[:S]
    return {"fg_snippets": torch.stack([fg[:, s:s + 8] for s in starts], 1),
            "bg_snippets": torch.stack([bg[:, s:s + 8] for s in starts], 1),
            "snippet_mask": torch.ones(n, S, dtype=torch.bool), "style": style}


def test_separates_toy_styles_on_held_out():
    train, test = style_videos(100, 0), style_videos(50, 1)
    m = StyleExtractor(fg_hidden=16, bg_hidden=16, video_hidden=16)
    m.set_normalization(m.compute_normalization([train]))
    opt = torch.optim.Adamax(m.parameters(), lr=2e-2)
    for i in range(60):
        idx = torch.randint(0, 100, (20,), generator=torch.Generator().manual_seed(i))
        loss, _ = m.compute_loss({k: v[idx] for k, v in train.items()})
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    with torch.no_grad():
        _, metrics = m.compute_loss(test)
    assert metrics["accuracy"] >= 0.9, float(metrics["accuracy"])


def test_snippet_frame_sees_box_motion_not_where_or_how_large():
    """fg_frame=snippet: moving the box or scaling it by a constant (another framing, distance or lens)
    leaves the network's input unchanged; the orientation passes through."""
    m = StyleExtractor(fg_frame="snippet")
    fg = torch.rand(2, 3, 8, 6) * 0.3 + 0.2
    moved = fg.clone()
    moved[..., :2] += torch.tensor([0.15, -0.1])
    moved[..., 2:4] *= 2.5
    a, b = m.fg_in_frame(fg), m.fg_in_frame(moved)
    assert torch.allclose(a[..., :4], b[..., :4], atol=1e-5)
    assert torch.equal(a[..., :, 0, :4], torch.zeros(2, 3, 4))
    assert torch.allclose(a[..., 3], torch.log(fg[..., 3] / fg[..., :1, 3]), atol=1e-6)
    assert torch.equal(a[..., 4:], fg[..., 4:])
    assert torch.equal(StyleExtractor(fg_frame="screen").fg_in_frame(fg), fg)
    with pytest.raises(ValueError, match="fg_frame"):
        StyleExtractor(fg_frame="world")


def test_normalised_attention_is_the_beta_weighted_mean_of_the_feature_lstm():
    """pooling=attention_norm: v = Σ β_t c_t / Σ β_t over the real snippets (the thesis divides by T)."""
    m = StyleExtractor(pooling="attention_norm").eval()
    b = make_batch()
    fg_e, _ = m.embed_snippets(b["fg_snippets"], b["bg_snippets"])
    v, beta_fg, _, _, _ = m.encode(*inputs(b))
    n = b["snippet_mask"].sum(1)
    for i in range(5):
        c, _ = m.fg_video.feature(fg_e[i:i + 1, :n[i]])
        w = beta_fg[i, :n[i]]
        assert torch.allclose(v[i, :80], (w[:, None] * c[0]).sum(0) / w.sum(), atol=1e-5)
    thesis = StyleExtractor(pooling="attention")
    thesis.load_state_dict(m.state_dict())
    assert not torch.allclose(thesis.eval().style_feature(*inputs(b)), v)


def test_snippet_turn_frame_turns_the_orientation_to_the_snippets_mean_direction():
    """fg_frame=snippet_turn: a front/back confusion of the whole snippet (θ + π) or another heading (any
    constant turn) gives the same input; the turn within the snippet stays."""
    m = StyleExtractor(fg_frame="snippet_turn")
    theta = torch.linspace(-0.3, 0.5, 8).view(1, 1, 8)
    fg = torch.rand(1, 1, 8, 6) * 0.3 + 0.2
    fg[..., 4], fg[..., 5] = torch.cos(theta), torch.sin(theta)
    flipped = fg.clone()
    flipped[..., 4], flipped[..., 5] = torch.cos(theta + math.pi), torch.sin(theta + math.pi)
    a, b = m.fg_in_frame(fg), m.fg_in_frame(flipped)
    assert torch.allclose(a, b, atol=1e-5)
    rel = torch.atan2(a[..., 5], a[..., 4])
    assert torch.allclose(rel - rel[..., :1], theta - theta[..., :1], atol=1e-5)
    assert torch.allclose(rel.mean(), torch.tensor(0.0), atol=1e-2)


def test_bg_floor_keeps_the_flows_pattern_and_drops_its_speed_above_the_floor(check_script, tmp_path):
    """bg_floor > 0: a snippet whose background moves twice as fast gives the same logits (the pattern,
    not the speed), while a snippet slower than the floor stays slow; 0 (the default) keeps the speed.
    The scripted module computes the same."""
    b = make_batch()
    for floor, same in ((0.2, True), (0.0, False)):
        m = StyleExtractor(bg_floor=floor).eval()
        m.set_normalization(m.compute_normalization([b]))
        y = m(*inputs(b))
        fast = m(b["fg_snippets"], b["bg_snippets"] * 2.0, b["snippet_mask"])
        assert torch.allclose(y, fast, atol=1e-5) == same, floor
    m = StyleExtractor(bg_floor=0.5)
    m.set_normalization(m.compute_normalization([b]))
    slow = b["bg_snippets"] * 1e-3  # RMS far under the floor: divided by the floor, not by its own RMS
    _, bg = m._normalize(b["fg_snippets"], slow)
    assert torch.allclose(bg, slow / m.bg_scale.repeat_interleave(64) / 0.5, atol=1e-7)
    check_script(m, inputs(b), tmp_path)
    with pytest.raises(ValueError, match="bg_floor"):
        StyleExtractor(bg_floor=-1.0)

from typing import Optional

import numpy as np
import pytest
import torch
from torch import nn

from mimicam.datasets.geometry import intrinsics, look_at, project
from mimicam.export.runtime.camera_motion import screen_height
from mimicam.export.runtime.policy import Observation, OneShotPolicy, lift_over_sphere
from mimicam.export.torchscript import export_model

W, H = 640, 480
K = intrinsics(W, H, 70.0)


class StandInExtractor(nn.Module):
    """Same exported methods and shapes as models/style_extractor.py (docs/interface.md §4)."""

    def __init__(self):
        super().__init__()
        self.fg = nn.Linear(6, 64)
        self.bg = nn.Linear(128, 128)
        self.video = nn.Linear(192, 160)
        self.cls = nn.Linear(160, 5)

    @torch.jit.export
    def embed_snippets(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor):
        return torch.tanh(self.fg(fg_snippets).mean(2)), torch.tanh(self.bg(bg_snippets).mean(2))

    @torch.jit.export
    def style_feature(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor, snippet_mask: torch.Tensor):
        fg, bg = self.embed_snippets(fg_snippets, bg_snippets)  # (B, S, 64), (B, S, 128)
        m = snippet_mask.float().unsqueeze(-1)  # (B, S, 1)
        pooled = (torch.cat([fg, bg], -1) * m).sum(1) / m.sum(1).clamp(min=1.0)  # (B, 192)
        return self.video(pooled)

    def forward(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor, snippet_mask: torch.Tensor):
        return self.cls(self.style_feature(fg_snippets, bg_snippets, snippet_mask))


class ScriptedMotion(nn.Module):
    """Stand-in predictor with the motion predictor's signature; outputs a fixed (ω, v, s) plus a
    vanishing dependence on its inputs (so they are used)."""

    def __init__(self, motion):
        super().__init__()
        self.register_buffer("target", torch.tensor(motion, dtype=torch.float32))

    def forward(self, style_feature, fg_embed, bg_embed, motion, motion_prev):
        dep = 0.0 * (style_feature.sum(1, keepdim=True) + fg_embed.sum(1, keepdim=True)
                     + bg_embed.sum(1, keepdim=True) + motion.sum(1, keepdim=True)
                     + motion_prev.sum(1, keepdim=True))  # (B, 1)
        return self.target.unsqueeze(0) + dep


def _export(tmp_path, motion):
    ex = export_model(StandInExtractor(), (torch.randn(1, 3, 8, 6), torch.randn(1, 3, 8, 128),
                                           torch.ones(1, 3, dtype=torch.bool)), tmp_path / "style.pt", {})
    mp = export_model(ScriptedMotion(motion), (torch.randn(2, 160), torch.randn(2, 64), torch.randn(2, 128),
                                               torch.randn(2, 7), torch.randn(2, 7)), tmp_path / "motion.pt", {})
    return ex, mp


def _policy(tmp_path, motion):
    ex, mp = _export(tmp_path, motion)
    pol = OneShotPolicy(ex, mp, K, (W, H), dt=0.25)
    rng = np.random.default_rng(0)
    feat = pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
    assert feat.shape == (160,)
    return pol


def _observe(p, R, subject, rng):
    uv, _ = project(np.stack([subject + [0, 0, 0.9], subject - [0, 0, 0.9]]), K, R, p)
    h = uv[1, 1] - uv[0, 1]
    box = np.array([uv[0, 0] - 0.2 * h, uv[0, 1], 0.4 * h, h])
    return Observation(rng.normal(size=(8, 6)), rng.normal(size=(8, 128)), p, R, bbox_xywh=box)


def test_policy_approaches_to_requested_size(tmp_path):
    s5 = screen_height(5.0, K[1, 1], H)
    pol = _policy(tmp_path, [0, 0, 0, 0, 0, 1, s5])  # fly forward until the subject looks as from 5 m
    subject = np.array([8.0, 0.0, 0.9])
    p = np.array([0.0, 0.0, 1.5])
    rng = np.random.default_rng(1)
    dists, totals, v = [], [], np.zeros(3)
    for _ in range(24):
        R = look_at(p, subject)
        obs = _observe(p, R, subject, rng)
        obs.velocity = v
        cmd = pol.step(obs)
        assert not cmd.trajectory.is_hover, cmd.status
        new_p = cmd.trajectory.evaluate(pol.dt)[0, :3]
        v = cmd.trajectory.evaluate(pol.dt, 1)[0, :3]
        assert np.linalg.norm(v) <= 1.5 + 1e-6
        assert np.linalg.norm(new_p - p) <= 1.5 * 0.25 + 1e-6  # v_max * dt
        p = new_p
        dists.append(np.linalg.norm(subject - p))
        totals.append(cmd.timings_ms["total"])
    assert dists[0] > 7.0 and abs(dists[-1] - 5.0) < 0.1, np.round(dists, 2)
    assert np.median(totals) < 40.0  # target 20 ms (see bench/bench_runtime.py); slack for a busy CI box
    assert cmd.gimbal is not None and np.all(np.isfinite(cmd.gimbal.error))


@pytest.mark.parametrize("feedback", ["flown", "predicted"])
def test_motion_feedback(tmp_path, feedback):
    """`predicted`: from the second step on, a_t is the last prediction's (ω, direction) with the measured
    size; `flown`: the motion the drone flew, as given."""
    out = np.array([0.0, 0.2, 0.0, 1.0, 0.0, 0.0, 0.3])
    ex, mp = _export(tmp_path, out.tolist())
    pol = OneShotPolicy(ex, mp, K, (W, H), dt=0.25, motion_feedback=feedback)
    rng = np.random.default_rng(0)
    pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
    seen = []
    real = pol.predict_motion
    pol.predict_motion = lambda fg, bg, m, m_prev=None: seen.append(np.array(m)) or real(fg, bg, m, m_prev)
    subject, p = np.array([8.0, 0.0, 0.9]), np.array([0.0, 0.0, 1.5])
    flown = [np.array([0.0, 0.0, 0.05, 0.0, 0.0, 1.0, 0.1]), np.array([0.0, 0.6, 0.0, 0.0, 0.6, 0.8, 0.12])]
    for m in flown:
        obs = _observe(p, look_at(p, subject), subject, rng)
        obs.motion = m
        pol.step(obs)
    np.testing.assert_allclose(seen[0], flown[0])
    want = flown[1] if feedback == "flown" else np.r_[out[:6], flown[1][6]]
    np.testing.assert_allclose(seen[1], want, atol=1e-6)


def test_unknown_motion_feedback_is_refused(tmp_path):
    ex, mp = _export(tmp_path, [0, 0, 0, 0, 0, 1, 0.2])
    with pytest.raises(ValueError, match="motion_feedback"):
        OneShotPolicy(ex, mp, K, (W, H), motion_feedback="both")


def test_nan_prediction_hovers(tmp_path):
    pol = _policy(tmp_path, [0, 0, 0, np.nan, 0, 1, 0.3])
    p = np.array([0.0, 0.0, 1.5])
    subject = np.array([8.0, 0.0, 0.9])
    cmd = pol.step(_observe(p, look_at(p, subject), subject, np.random.default_rng(0)))
    assert cmd.status == "hover:nan" and cmd.trajectory.is_hover
    np.testing.assert_allclose(cmd.trajectory.evaluate(0.2)[0, :3], p)


def test_safety_sphere_is_never_entered_the_approach_rises_over_it(tmp_path):
    s1 = screen_height(1.0, K[1, 1], H)  # asks to get within 1 m: inside the 2 m sphere
    pol = _policy(tmp_path, [0, 0, 0, 0, 0, 1, s1])
    radius = pol.planner.safety_radius
    ts = np.linspace(0.0, 0.25, 26)
    # already at the sphere, flying at the subject: too late to climb over it, so it stops
    subject = np.array([2.2, 0.0, 1.5])
    p = np.array([0.0, 0.0, 1.5])
    obs = _observe(p, look_at(p, subject), subject, np.random.default_rng(0))
    obs.velocity = np.array([1.5, 0.0, 0.0])
    cmd = pol.step(obs)
    assert cmd.status.startswith("hover")
    np.testing.assert_allclose(cmd.trajectory.evaluate(0.25)[0, :3], p)
    # a metre above the subject's centre, 2.3 m short: it flies on over, never inside the sphere
    pol = _policy(tmp_path, [0, 0, 0, 0, 0, 1, s1])
    subject = np.array([2.3, 0.0, 1.5])
    p = np.array([0.0, 0.0, 2.5])
    obs = _observe(p, look_at(p, subject), subject, np.random.default_rng(0))
    obs.velocity = np.array([1.5, 0.0, 0.0])
    cmd = pol.step(obs)
    path = np.stack([cmd.trajectory.evaluate(t)[0, :3] for t in ts])
    assert not cmd.status.startswith("hover") and path[-1, 0] > p[0] + 0.2
    assert np.linalg.norm(path - subject, axis=1).min() >= radius - 1e-6


def test_lift_over_sphere_known_answers():
    subject = np.array([0.0, 0.0, 1.0])
    assert lift_over_sphere(np.array([3.0, 0.0, 1.0]), subject, 2.0) is None  # outside: kept
    up = lift_over_sphere(np.array([1.2, 0.0, 1.0]), subject, 2.0)  # 1.2 m off: raised by sqrt(4 - 1.44)
    np.testing.assert_allclose(up, [1.2, 0.0, 1.0 + 1.6])
    assert lift_over_sphere(np.array([1.2, 0.0, 1.0]), np.full(3, np.nan), 2.0) is None


def test_no_subject_and_no_demo(tmp_path):
    pol = _policy(tmp_path, [0, 0, 0, 0, 0, 1, 0.3])
    p = np.array([0.0, 0.0, 1.5])
    obs = Observation(np.zeros((8, 6)), np.zeros((8, 128)), p, np.eye(3), bbox_xywh=None)
    assert pol.step(obs).status == "hover:no-subject"
    ex, mp = _export(tmp_path, [0, 0, 0, 0, 0, 1, 0.3])
    with pytest.raises(RuntimeError, match="set_demo"):
        OneShotPolicy(ex, mp, K, (W, H)).step(obs)


def test_policy_runs_the_real_exported_models(exported_models):
    ex, pr = exported_models["style_extractor"], exported_models["motion_predictor"]
    pol = OneShotPolicy(ex["path"], pr["path"], K, (W, H))
    rng = np.random.default_rng(0)
    pol.set_demo(rng.normal(size=(5, 8, 6)), rng.normal(size=(5, 8, 128)))
    p, subject = np.array([0.0, 0.0, 1.5]), np.array([8.0, 0.0, 0.9])
    cmd = pol.step(_observe(p, look_at(p, subject), subject, rng))
    assert cmd.motion.shape == (7,) and np.all(np.isfinite(cmd.motion))
    assert abs(np.linalg.norm(cmd.motion[3:6]) - 1) < 1e-5  # the predictor normalises the direction
    # finite motion towards a subject 8 m away: the drone flies (was: any status at all, hover included)
    assert cmd.status in ("ok", "extended") and not cmd.trajectory.is_hover, cmd.status


def test_gimbal_pd_corrects_a_yaw_disturbance(tmp_path):
    from mimicam.export.runtime.camera_motion import level_rotation

    subject = np.array([6.0, 0.0, 1.5])
    pol = _policy(tmp_path, [0, 0, 0, 0, 0, 1, screen_height(6.0, K[1, 1], H)])  # hold still, no turn
    p = np.array([0.0, 0.0, 1.5])
    rng = np.random.default_rng(0)
    cmd = pol.step(_observe(p, level_rotation(0.0, 0.0), subject, rng))
    assert cmd.trajectory.evaluate(0.25)[0, 3] == pytest.approx(0.0, abs=1e-9)
    cmd = pol.step(_observe(p, level_rotation(0.1, 0.0), subject, rng))  # a gust turned the drone left
    yaw_next = cmd.trajectory.evaluate(0.25)[0, 3]
    e, dt = -0.1, 0.25  # angle error; the previous step's error was 0
    expected = 0.1 + (pol.gimbal.kp * e + pol.gimbal.kd * e / dt) * dt  # PD turns back right
    assert yaw_next == pytest.approx(expected, abs=2e-3)
    assert cmd.gimbal.error[0] == pytest.approx(-0.1, abs=0.01)


def test_runtime_folder_ships_alone(tmp_path):
    """The drone gets only export/runtime/: copied elsewhere it imports with numpy, OpenCV and torch."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    src = Path(__file__).resolve().parents[3] / "export" / "runtime"
    shutil.copytree(src, tmp_path / "onboard", ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import sys, onboard.policy, onboard.essential; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('mimicam', 'hydra', 'omegaconf', 'lerobot')]; "
            "assert not bad, bad; print('ALONE-OK')")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(tmp_path), "OMP_NUM_THREADS": "1"}, check=False)
    assert res.returncode == 0 and "ALONE-OK" in res.stdout, res.stderr[-2000:]


@pytest.mark.parametrize("mode", ["rest", "carry"])
def test_carried_accelerations_let_the_segments_turn_at_an_orbit_rate(mode):
    """An orbit at 3.1 m/s turning 0.64 rad/s (2 m/s² centripetal, half the drone's 4) asks a 0.5 m/s
    velocity change per 0.25 s segment. Rest-to-rest accelerations allow 0.4 a_max Δt = 0.4 m/s (the
    bump of each segment peaks at ~2x its mean), so the heading lags and the orbit spirals out;
    constant-acceleration segments ("carry", dv_share 0.6) follow the turn within the drone's limit."""
    from mimicam.export.runtime.camera_motion import Waypoint, level_rotation
    from mimicam.export.runtime.minsnap import MinSnapPlanner

    dt, speed, w = 0.25, 3.12, 0.64
    planner = MinSnapPlanner(v_max=8.0, a_max=4.0, segment_accel=mode, dv_share=0.6 if mode == "carry" else 0.4)
    pol = OneShotPolicy(None, None, K, (W, H), dt=dt, planner=planner)
    p, v, heading = np.array([0.0, 0.0, 2.0]), np.array([speed, 0.0, 0.0]), 0.0
    peak = 0.0
    for _ in range(10):
        heading += w * dt  # the requested velocity turns at w
        v_des = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
        wp = Waypoint(p + v_des * dt, level_rotation(heading, 0.0), heading, 0.0, speed * dt, float("nan"),
                      goal_step=float("inf"))
        traj = pol.plan_segment(np.array([*p, heading]), v, wp, None)
        assert not traj.is_hover
        peak = max(peak, float(np.abs(traj.sample(20, 2)[1][:, :3]).max()))
        p, v = traj.evaluate(dt)[0, :3], traj.evaluate(dt, 1)[0, :3]
    lag = np.degrees(abs(np.angle(np.exp(1j * (heading - np.arctan2(v[1], v[0]))))))
    if mode == "carry":
        assert lag < 5.0 and peak <= 4.0 + 1e-6
    else:
        assert lag > 10.0


@pytest.mark.parametrize("target", ["predicted", "demo"])
def test_gimbal_target_demo_turns_towards_the_demos_framing(tmp_path, target):
    """gimbal_target="demo": the subject is kept where the demo has it (set_framing); the P turn to it is
    the step's own orientation (no PD yaw correction on top). "predicted" ignores the demo's framing."""
    from mimicam.export.runtime.camera_motion import level_rotation

    ex, mp = _export(tmp_path, [0, 0, 0, 0, 0, 1, screen_height(6.0, K[1, 1], H)])  # hold still, no turn
    pol = OneShotPolicy(ex, mp, K, (W, H), dt=0.25, gimbal_target=target)
    rng = np.random.default_rng(0)
    pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
    subject, p = np.array([6.0, 0.0, 1.5]), np.array([0.0, 0.0, 1.5])
    obs = _observe(p, level_rotation(0.0, 0.0), subject, rng)
    x, y, w, h = obs.bbox_xywh
    u_demo = K[0, 2] + K[0, 0] * np.tan(0.1)  # the demo has the subject 0.1 rad right of the centre
    pol.set_framing(np.array([u_demo / W, (y + h / 2) / H, w / W, h / H]))
    yaw_next = pol.step(obs).trajectory.evaluate(0.25)[0, 3]
    # the subject is left of where the demo has it: turn left (yaw up) by kp * 0.1 rad/s over the step
    assert yaw_next == pytest.approx(pol.gimbal.kp * 0.1 * 0.25 if target == "demo" else 0.0, abs=2e-3)
    pol.set_framing(np.array([1.2, 0.5, 0.1, 0.2]))  # off-screen in the demo: no target
    assert pol.framing_uv is None
    with pytest.raises(ValueError, match="gimbal_target"):
        OneShotPolicy(ex, mp, K, (W, H), gimbal_target="centre")


class DemoMotion(nn.Module):
    """Stand-in predictor that takes the optional demo motion and returns it (its input a_t without one)."""

    def forward(self, style_feature: torch.Tensor, fg_embed: torch.Tensor, bg_embed: torch.Tensor,
                motion: torch.Tensor, motion_prev: torch.Tensor, demo_motion: Optional[torch.Tensor] = None):
        return motion if demo_motion is None else demo_motion


def test_demo_motion_reaches_a_predictor_that_takes_it(tmp_path):
    """A predictor exported with the optional `demo_motion` argument gets the demo's motion of
    `set_demo_motion`; one exported without it (ScriptedMotion) is never handed one."""
    ex, old = _export(tmp_path, [0, 0, 0, 0, 0, 1, 0.2])
    new = tmp_path / "motion_demo.pt"
    torch.jit.script(DemoMotion()).save(str(new))
    rng = np.random.default_rng(0)
    fg, bg, a = rng.normal(size=(8, 6)), rng.normal(size=(8, 128)), np.array([0, 0, 0, 0, 0, 1, 0.2])
    demo = np.array([0.0, 0.4, 0.0, 1.0, 0.0, 0.0, 0.25])
    for path, takes in ((new, True), (old, False)):
        pol = OneShotPolicy(ex, str(path), K, (W, H))
        pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
        assert pol._takes_demo is takes
        pol.set_demo_motion(demo)
        out = pol.predict_motion(fg, bg, a)
        if takes:
            np.testing.assert_allclose(out, demo, atol=1e-6)
            pol.set_demo_motion(np.full(7, np.nan))  # not finite: none
            np.testing.assert_allclose(pol.predict_motion(fg, bg, a), a, atol=1e-6)
            pol.set_demo_motion(demo, direction_valid=False)  # a rotation-only label: its turn, not its direction
            np.testing.assert_allclose(pol.predict_motion(fg, bg, a), np.r_[demo[:3], a[3:6], demo[6]], atol=1e-6)
        else:
            np.testing.assert_allclose(out, [0, 0, 0, 0, 0, 1, 0.2], atol=1e-6)


def _size_policy(tmp_path, monkeypatch, target):
    """(policy with size_target=target, an observation, the sizes its steps hand next_waypoint, the s its
    stand-in predictor outputs, the exported extractor and predictor)."""
    s_pred = screen_height(6.0, K[1, 1], H)
    ex, mp = _export(tmp_path, [0, 0, 0, 0, 0, 1, s_pred])
    subject, p = np.array([8.0, 0.0, 0.9]), np.array([0.0, 0.0, 1.5])
    rng = np.random.default_rng(0)
    seen = []
    import mimicam.export.runtime.policy as P

    real = P.next_waypoint
    monkeypatch.setattr(P, "next_waypoint", lambda *a, **k: seen.append(a[4]) or real(*a, **k))
    pol = OneShotPolicy(ex, mp, K, (W, H), size_target=target)
    pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
    return pol, _observe(p, look_at(p, subject), subject, rng), seen, s_pred, ex, mp


@pytest.mark.parametrize("target", ["predicted", "demo"])
def test_size_target_sets_the_size_the_step_aims_at(tmp_path, target, monkeypatch):
    """predicted: the network's s; demo: the demo's box height now (0 where it is off screen: the drone
    coasts). Checked on the size the step's camera-motion estimation is given."""
    pol, obs, seen, s_pred, ex, mp = _size_policy(tmp_path, monkeypatch, target)
    pol.set_framing(np.array([0.5, 0.5, 0.05, 0.3]))
    pol.step(obs)
    pol.set_framing(np.array([1.2, 0.5, 0.05, 0.3]))  # off screen in the demo
    pol.step(obs)
    want = {"predicted": [s_pred, s_pred], "demo": [0.3, 0.0]}[target]
    np.testing.assert_allclose(seen, want, rtol=1e-5)


def test_size_target_ratio_applies_the_demos_size_change_to_the_measured_size(tmp_path, monkeypatch):
    """ratio: the measured box height times the demo's change over the step (set_framing's size_ratio);
    without a demo ratio (off-screen demo, none given) the predictor's s."""
    pol, obs, seen, s_pred, ex, mp = _size_policy(tmp_path, monkeypatch, "ratio")
    measured = obs.bbox_xywh[3] / H
    pol.set_framing(np.array([0.5, 0.5, 0.05, 0.2]), size_ratio=1.1)  # the demo approaches: +10 %
    pol.step(obs)
    pol.set_framing(np.array([0.5, 0.5, 0.05, 0.2]))  # no size change given
    pol.step(obs)
    pol.set_framing(np.array([1.2, 0.5, 0.05, 0.2]), size_ratio=1.1)  # off screen in the demo
    pol.step(obs)
    np.testing.assert_allclose(seen, [measured * 1.1, s_pred, s_pred], rtol=1e-5)
    with pytest.raises(ValueError, match="size_target"):
        OneShotPolicy(ex, mp, K, (W, H), size_target="both")


@pytest.mark.parametrize("start", ["predicted", "demo"])
def test_segment_start_seeds_the_motion_history_with_the_demos(tmp_path, start):
    """demo: after begin_segment the predictor is given the demo's (ω, direction) there as a_t and
    a_{t-1} (the size measured); predicted: begin_segment changes nothing. A motion that is not finite
    is ignored either way."""
    out = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.3])
    ex, mp = _export(tmp_path, out.tolist())
    pol = OneShotPolicy(ex, mp, K, (W, H), dt=0.25, motion_feedback="predicted", segment_start=start)
    rng = np.random.default_rng(0)
    pol.set_demo(rng.normal(size=(6, 8, 6)), rng.normal(size=(6, 8, 128)))
    seen = []
    real = pol.predict_motion
    pol.predict_motion = lambda fg, bg, m, m_prev=None: seen.append((np.array(m), np.array(m_prev))) \
        or real(fg, bg, m, m_prev)
    subject, p = np.array([8.0, 0.0, 0.9]), np.array([0.0, 0.0, 1.5])
    flown = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1])
    demo = np.array([0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.25])  # an orbit's turn and sideways step
    obs = _observe(p, look_at(p, subject), subject, rng)
    obs.motion = flown
    pol.step(obs)
    pol.begin_segment(np.full(7, np.nan))
    pol.begin_segment(demo)
    pol.step(obs)
    a_t, a_prev = seen[1]
    if start == "demo":
        np.testing.assert_allclose(a_t, np.r_[demo[:6], flown[6]], atol=1e-6)
        np.testing.assert_allclose(a_prev, demo, atol=1e-6)
    else:
        np.testing.assert_allclose(a_t, np.r_[out[:6], flown[6]], atol=1e-6)
        np.testing.assert_allclose(a_prev, flown, atol=1e-6)
    with pytest.raises(ValueError, match="segment_start"):
        OneShotPolicy(ex, mp, K, (W, H), segment_start="both")

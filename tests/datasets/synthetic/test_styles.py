"""Geometric checks of the camera styles on many random subject motions (no rendering), and the known
answers of the shared style tests (datasets/synthetic/style_tests.py, also the flight score's): every
style clip the renderer makes passes its own style's test and fails the others'."""

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_IDS, STYLE_NAMES, camera_in_subject_frame
from mimicam.datasets.synthetic.errors import SynthConfigError
from mimicam.datasets.synthetic.motion import procedural_motion
from mimicam.datasets.synthetic.style_tests import (
    THRESHOLDS,
    segment_frames,
    style_passes,
    style_verdicts,
    subject_frame_path,
)
from mimicam.datasets.synthetic.styles import (
    Limits,
    TrajectoryError,
    camera_yaw,
    make_trajectory,
    pure_frames,
    subject_ref,
)

FPS = 12
MOTIONS = ("walk", "run", "stand_turn", "jump", "gesture")
LIM = Limits()


def _clips(style, n=25, seconds=12.0, motions=MOTIONS, speed_max=None):
    """(motion, ref, trajectory) for n random clips of a style; a clip whose subject motion admits
    no trajectory is redrawn (as the generator does). `speed_max`: walkers and runners at 0.5-1 times
    it (as eval/flight/scene.py makes flight scenes)."""
    out = []
    t = np.arange(int(seconds * FPS)) / FPS
    for seed in range(n):
        rng = np.random.default_rng(1000 + seed)
        for _ in range(5):
            kind = motions[seed % len(motions)]
            speed = None if speed_max is None or kind not in ("walk", "run") else rng.uniform(0.5, 1.0) * speed_max
            m = procedural_motion(rng, t, rng.uniform(1.6, 1.9), kind, speed=speed)
            ref = subject_ref(m)
            try:
                out.append((m, ref, make_trajectory(rng, ref, [style], LIM)))
                break
            except TrajectoryError:
                continue
        else:
            pytest.fail(f"no {style} trajectory for seed {seed}")
    return out


def _assert_limits(m, traj):
    P = traj.positions
    v = np.linalg.norm(np.gradient(P, 1 / FPS, axis=0), axis=1)
    a = np.linalg.norm(np.diff(P, 2, axis=0), axis=1) * FPS ** 2
    assert v.max() <= LIM.v_max * 1.05 and a.max() <= LIM.a_max * 1.05
    d = np.linalg.norm(P - m.centre(), axis=1)
    assert d.min() >= LIM.safety_distance / 1.05


def test_orbit_sweeps_90_degrees_at_constant_radius():
    for m, ref, traj in _clips("orbiting"):
        rel = traj.positions - m.centre()
        ang = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        assert abs(ang[-1] - ang[0]) >= np.deg2rad(90)
        r = np.hypot(rel[:, 0], rel[:, 1])
        assert (r.max() - r.min()) / np.median(r) < 0.2, (r.min(), r.max())
        _assert_limits(m, traj)
        assert (traj.style == STYLE_IDS["orbiting"]).all()


def test_follow_keeps_distance_within_15_percent():
    for m, ref, traj in _clips("follow", motions=("walk", "run")):
        d = np.linalg.norm(traj.positions - m.centre(), axis=1)
        med = np.median(d)
        assert np.all(np.abs(d - med) <= 0.15 * med), (d.min(), d.max(), med)
        # behind or beside the subject, never ahead of it
        Ts = camera_in_subject_frame(m.keypoints3d, traj.positions)
        assert np.mean(Ts[:, 0] < 0.5 * med) > 0.9
        _assert_limits(m, traj)


def test_super_dolly_stays_in_front_moving_backwards():
    for m, ref, traj in _clips("super-dolly", motions=("walk", "run")):
        Ts = camera_in_subject_frame(m.keypoints3d, traj.positions)       # (T, 3)
        assert np.mean(Ts[:, 0] > 0) > 0.95, Ts[:, 0].min()
        v = np.gradient(traj.positions, 1 / FPS, axis=0)
        axis = traj.R_c2w[:, :, 2]                                       # optical axis, world
        backwards = np.einsum("ti,ti->t", v, axis) < 0
        assert backwards.mean() > 0.95
        _assert_limits(m, traj)


def test_fly_by_straight_line_while_yawing():
    for m, ref, traj in _clips("fly-by"):
        P = traj.positions
        c = P.mean(0)
        _, _, vt = np.linalg.svd(P - c)
        resid = np.linalg.norm((P - c) - np.outer((P - c) @ vt[0], vt[0]), axis=1)
        length = np.linalg.norm(P[-1] - P[0])
        assert resid.max() < 0.01 * length
        assert np.ptp(camera_yaw(traj.R_c2w)) >= np.deg2rad(30)
        _assert_limits(m, traj)


def test_fly_through_translates_without_rotating():
    for m, ref, traj in _clips("fly-through"):
        assert np.ptp(camera_yaw(traj.R_c2w)) <= np.deg2rad(5)
        assert np.linalg.norm(traj.positions[-1] - traj.positions[0]) > 10.0
        # the camera passes the subject: the horizontal distance first shrinks then grows
        d = np.linalg.norm((traj.positions - m.centre())[:, :2], axis=1)
        k = int(np.argmin(d))
        assert d[k] < 1.5 and 0 < k < len(d) - 1
        _assert_limits(m, traj)


def _path(m, ref, traj):
    return subject_frame_path(m.times, traj.positions, traj.R_c2w, ref)


#: the subject motions flight scenes give each style (eval/flight/scene.py: a walker for follow and
#: super-dolly, no runner otherwise, at most 1.4 m/s)
FLIGHT_MOTIONS = {s: ("walk", "run") if s in ("follow", "super-dolly") else ("walk", "stand_turn", "gesture", "jump")
                  for s in STYLE_NAMES}


@pytest.mark.parametrize("seconds", [6.0, 12.0])
def test_style_tests_known_answers_on_renderer_clips(seconds):
    """Each renderer style clip, with the flight's subject motions, passes its own style's test and
    fails every other style's (demo lengths of `make demo` and the default flight)."""
    for style in STYLE_NAMES:
        for m, ref, traj in _clips(style, n=20, seconds=seconds, motions=FLIGHT_MOTIONS[style], speed_max=1.4):
            verdict = style_verdicts(_path(m, ref, traj))
            assert verdict == {s: s == style for s in STYLE_NAMES}, (style, m.kind, verdict,
                                                                     style_passes(style, _path(m, ref, traj))[1])


def test_style_tests_on_the_datasets_motions():
    """Over every procedural motion the dataset uses (runners too), every renderer clip passes its own
    test (the generator redraws one that does not) and rarely another's (<= 5 %): an orbit of a subject
    whose path turns with it by about the orbit's sweep is, relative to the subject, a follow or a front dolly."""
    for style in STYLE_NAMES:
        clips = _clips(style, n=30, motions=MOTIONS if style not in ("follow", "super-dolly") else ("walk", "run"))
        verdicts = [style_verdicts(_path(m, ref, traj)) for m, ref, traj in clips]
        own = np.mean([v[style] for v in verdicts])
        other = np.mean([v[s] for v in verdicts for s in STYLE_NAMES if s != style])
        assert own == 1.0 and other <= 0.05, (style, own, other)


def test_a_clip_that_fails_its_styles_test_is_redrawn():
    """check_style_shape names a single-style path that does not meet its label's geometric test (an orbit
    labelled follow), so make_trajectory draws again; the random camera has no test to meet."""
    from dataclasses import replace

    from mimicam.datasets.synthetic.styles import check_style_shape

    m, ref, orbit = _clips("orbiting", n=1, seconds=6.0, motions=("walk",), speed_max=1.4)[0]
    assert check_style_shape(orbit, ref) == []
    as_follow = replace(orbit, segments=[dict(orbit.segments[0], style="follow")])
    problems = check_style_shape(as_follow, ref)
    assert len(problems) == 1 and problems[0].startswith("follow fails its geometric test"), problems
    assert check_style_shape(replace(orbit, segments=[dict(orbit.segments[0], style="random")]), ref) == []


def test_a_mixed_clip_whose_segment_fails_its_test_is_redrawn():
    """check_style_shape judges each segment of a mix as the flight score does (segment_frames, amounts
    scaled by its share): a 6 s follow+orbiting flight demo passes, and names its orbit segment once it is
    labelled fly-through."""
    from dataclasses import replace

    from mimicam.datasets.synthetic.styles import check_style_shape

    t = np.arange(round(6.0 * FPS) + 1) / FPS
    rng = np.random.default_rng(3)
    m = procedural_motion(rng, t, 1.75, "walk", speed=1.0)
    ref = subject_ref(m)
    mix = make_trajectory(rng, ref, ["follow", "orbiting"], LIM, tries=20)
    assert check_style_shape(mix, ref) == []
    wrong = replace(mix, segments=[mix.segments[0], dict(mix.segments[1], style="fly-through")])
    problems = check_style_shape(wrong, ref)
    assert len(problems) == 1 and problems[0].startswith("segment 1 (fly-through) fails its geometric test"), problems


def test_style_tests_reject_a_hover_and_know_their_thresholds():
    """A camera that hovers where the scripted one starts fails every style (a walking subject passes it
    by, a standing one is never circled); the thresholds sit under the renderer's own guarantees."""
    for style in STYLE_NAMES:
        for m, ref, traj in _clips(style, n=4, seconds=6.0, motions=FLIGHT_MOTIONS[style], speed_max=1.4):
            still = np.repeat(traj.positions[:1], len(traj.positions), 0)
            R = np.repeat(traj.R_c2w[:1], len(traj.positions), 0)
            assert not any(style_verdicts(subject_frame_path(m.times, still, R, ref)).values()), (style, m.kind)
    assert THRESHOLDS.orbit_sweep_deg < 95 and THRESHOLDS.fly_by_yaw_deg < 35  # check_style_shape's limits


def test_mixed_clips_switch_at_labelled_frames():
    t = np.arange(12 * FPS) / FPS
    for seed, styles in enumerate([["orbiting", "fly-through"], ["follow", "orbiting"], ["fly-through", "follow"],
                                   ["follow", "super-dolly", "orbiting"], ["orbiting", "follow", "fly-by"]] * 3):
        rng = np.random.default_rng(seed)
        for _ in range(6):
            m = procedural_motion(rng, t, 1.75, "walk")
            ref = subject_ref(m)
            try:
                traj = make_trajectory(rng, ref, styles, LIM)
                break
            except TrajectoryError:
                continue
        else:
            pytest.fail(f"no mixed trajectory {styles}")
        path = _path(m, subject_ref(m), traj)
        # labels: contiguous segments covering [0, T) in order
        assert traj.segments[0]["start"] == 0 and traj.segments[-1]["end"] == len(t)
        for k, seg in enumerate(traj.segments):
            assert seg["style"] == styles[k]
            assert (traj.style[seg["start"]:seg["end"]] == STYLE_IDS[styles[k]]).all()
            if k:
                assert seg["start"] == traj.segments[k - 1]["end"]
                a, b = seg["transition"]
                assert a < seg["start"] < b                              # the switch is inside the blend
            idx = pure_frames(traj, k)
            assert np.array_equal(segment_frames(traj.segments, k), idx if len(idx) >= 6 else
                                  np.arange(seg["start"], seg["end"]))
            # judged per segment as the flight score does: the generator redraws a mix that fails
            ok, det = style_passes(styles[k], path, segment_frames(traj.segments, k), len(t))
            assert ok, (styles, k, det)
            if styles[k] == "follow" and len(idx) >= 6:  # (a short orbit segment may look like a follow: not the converse)
                assert not style_passes("orbiting", path, idx, len(t))[0], (styles, k)
        # continuous position and velocity: bounded acceleration, no jumps
        _assert_limits(m, traj)


def test_random_camera_motion_and_errors():
    t = np.arange(6 * FPS) / FPS
    rng = np.random.default_rng(0)
    m = procedural_motion(rng, t, 1.75, "walk")
    traj = make_trajectory(rng, subject_ref(m), ["random"], LIM)
    assert (traj.style == -1).all()
    _assert_limits(m, traj)
    with pytest.raises(SynthConfigError, match="unknown style 'dolly-zoom'"):
        make_trajectory(rng, subject_ref(m), ["dolly-zoom"], LIM)
    with pytest.raises(SynthConfigError, match="impossible drone limits"):
        Limits(v_max=0.0)
    with pytest.raises(SynthConfigError, match="too tight"):
        Limits(v_max=0.5)


def test_hover_camera_drifts_slowly_and_a_no_style_path_passes_none_of_the_five():
    """The hovering camera (a camera of no style) stays within its 0.5 m/s drift plus the share of the
    subject's motion it trails, keeps the drone limits, and with `no_style` every path it (or the random
    camera) makes fails all five geometric tests. Without `no_style` some do not: 4 of 60 hovers, 1 of 60
    random paths pass one, mostly fly-by (a runner passing the hovering drone is a fly-by relative to him)."""
    from mimicam.datasets.synthetic.styles import passes_a_style

    t = np.arange(12 * FPS) / FPS
    rng = np.random.default_rng(20)  # a known answer: this walker passes the hovering drone as in a fly-by
    ref = subject_ref(procedural_motion(rng, t, 1.75, "walk"))
    state = rng.bit_generator.state
    assert passes_a_style(make_trajectory(rng, ref, ["hover"], LIM, tries=30), ref) == \
        ["a hover path passes the fly-by test"]
    rng.bit_generator.state = state
    assert passes_a_style(make_trajectory(rng, ref, ["hover"], LIM, tries=30, no_style=True), ref) == []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        kind = MOTIONS[seed % len(MOTIONS)]
        m = procedural_motion(rng, t, 1.75, kind)
        ref = subject_ref(m)
        for camera in ("hover", "random"):
            traj = make_trajectory(rng, ref, [camera], LIM, tries=30, no_style=True)
            assert (traj.style == -1).all()
            _assert_limits(m, traj)
            assert not any(style_verdicts(_path(m, ref, traj)).values()), (seed, camera)
            assert passes_a_style(traj, ref) == []
            if camera == "hover":
                v = np.linalg.norm(np.gradient(traj.positions, 1 / FPS, axis=0), axis=1)
                assert v.max() <= 0.5 + 0.4 * ref.speed.max() + 0.05, (seed, kind, v.max())

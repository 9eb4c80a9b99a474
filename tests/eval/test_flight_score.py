"""The flight's imitation score (issue #17, eval/flight/score.py `imitation`): style success from the
shared geometric style tests, the subject-frame path error, the lost fraction relative to the demo's,
the learned judge; known answers on short flights at a tiny size."""

import functools

import numpy as np
import pytest
import torch

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval.flight.fly import fly, make_policy
from mimicam.eval.flight.scene import make_scene, scene_spec
from mimicam.eval.flight.score import (
    imitation,
    judge_clip,
    judge_scores,
    judged_segments,
    path_error,
    path_features,
    style_success_by_style,
    subject_path,
    summarise,
)
from mimicam.export.runtime.camera_motion import yaw_pitch
from mimicam.export.runtime.minsnap import hover
from mimicam.export.runtime.policy import Command

W, H = 160, 120
SECONDS = 4.0  # long enough for the held criteria to see 2 s after the settling time
FOLLOW = {"distance": 6.0, "height": 1.5}
# a small world (scenes in well under a second) with procedural subjects, whether or not ../shared's BVH files are there
SPEC = scene_spec({"world": {"texture_size": 256, "n_objects": 12}, "motions": {"bvh_fraction": 0.0}})


class Hover:
    """A policy that holds its start pose: it films no style."""

    def step(self, obs, extras=None):
        yaw, _ = yaw_pitch(obs.R_c2w)
        pose = np.array([*obs.position, yaw])
        return Command(hover(pose, "test", 0.25), None, None, np.full(7, np.nan), np.full(3, np.nan), "hover:test",
                       {"total": 0.0})


@functools.lru_cache(maxsize=16)
def _demo_and_scene(style, seed):
    """A demo scene, its demo flight, and a new scene of the same style (as the flight task makes them)."""
    demo = make_scene([style], 2 * seed, SECONDS, W, H, name=f"demo {style}", spec=SPEC)
    scene = make_scene([style], 2 * seed + 1, SECONDS, W, H, avoid_motion=demo.motion.kind.split("/")[0],
                       speed_max=1.4, name=style, spec=SPEC)
    return demo, scene, fly(demo, None, keep_frames=False)


def _score(pol, demo, scene, demo_rec):
    rec = fly(scene, pol, keep_frames=False)
    labelled = scene if pol is None else demo
    segs = judged_segments(labelled.expert.segments, labelled.n_frames, len(rec.positions))
    return imitation(rec, demo_rec, scene, demo, segs, scene.size), rec


def test_expert_in_its_own_demo_scene_has_zero_path_error():
    demo, _, demo_rec = _demo_and_scene("orbiting", 3)
    again = fly(demo, None, keep_frames=False)
    r = imitation(again, demo_rec, demo, demo, judged_segments(demo.expert.segments, demo.n_frames, demo.n_frames),
                  demo.size)
    assert r["style_success"] == 1.0 and r["style_segments"][0]["passed"] and not r["style_segments"][0]["failed"]
    assert r["path_error"] == pytest.approx(0.0, abs=1e-12) and r["path_distance_ratio"] == pytest.approx(1.0)
    assert r["lost_vs_demo"] == 0.0 and r["demo_lost_fraction"] == pytest.approx(r["lost_vs_demo"] + r["demo_lost_fraction"])


def test_score_ranks_expert_above_follow_on_non_follow_demos():
    """The scripted expert films the demo's style in the new scene, the follow controller does not."""
    for style in ("orbiting", "fly-by"):
        demo, scene, demo_rec = _demo_and_scene(style, 5)
        expert, _ = _score(None, demo, scene, demo_rec)
        follow, _ = _score(make_policy("follow", scene, demo_rec, {}, 0.25, None, FOLLOW, {}), demo, scene, demo_rec)
        assert expert["style_success"] == 1.0 and follow["style_success"] == 0.0, (style, follow["style_segments"])
        assert follow["style_segments"][0]["failed"]  # says which criterion failed


def test_a_hovering_policy_fails_every_demo():
    for style in STYLE_NAMES:
        demo, scene, demo_rec = _demo_and_scene(style, 5)
        r, rec = _score(Hover(), demo, scene, demo_rec)
        p = np.asarray(rec.positions)
        assert np.abs(p[-1] - p[-6]).max() < 1e-3  # it braked from the start speed and hovered
        assert r["style_success"] == 0.0, (style, r["style_segments"])
        assert np.isfinite(r["path_error"]) and r["path_error"] > 0


def _path_feats(n=40, sweep=120.0):
    u = np.linspace(0, 1, n)
    return np.stack([sweep * u, 20 + 5 * u, np.log(6 + u), 0.2 + 0.05 * u], 1)


def test_path_error_known_answers():
    demo = _path_feats()
    assert path_error(demo, demo)["path_error"] == pytest.approx(0.0, abs=1e-12)
    # the same path flown the other way round (mirrored azimuth) or at another pace: no error
    assert path_error(demo * [-1, 1, 1, 1], demo)["path_error"] == pytest.approx(0.0, abs=1e-12)
    slow = _path_feats(40)[np.minimum((np.linspace(0, 1, 40) ** 1.3 * 39).round().astype(int), 39)]
    assert path_error(slow, demo)["path_error"] < 0.02
    # an offset of one unit in one of the four components costs 1/4, in the component's own units
    e = path_error(demo + [0, 30.0, 0, 0], demo)
    assert e["path_error"] == pytest.approx(0.25) and e["path_elevation_deg"] == pytest.approx(30.0)
    e = path_error(demo + [0, 0, np.log(2.0), 0], demo)
    assert e["path_distance_ratio"] == pytest.approx(2.0) and e["path_error"] == pytest.approx(0.25)
    # a camera that does not orbit: the azimuth error grows with the demo's sweep
    still = demo * [0, 1, 1, 1]
    assert path_error(still, demo)["path_azimuth_deg"] > 30 and path_error(still, _path_feats(sweep=300.0))[
        "path_error"] > path_error(still, demo)["path_error"]


def test_path_features_of_a_flight():
    demo, _, rec = _demo_and_scene("orbiting", 3)
    f = path_features(subject_path(rec, demo), rec.box_h, H)
    assert f.shape == (demo.n_frames, 4) and f[0, 0] == 0.0
    assert abs(f[-1, 0]) >= 90  # the orbit's azimuth change
    assert np.allclose(np.exp(f[:, 2]), np.linalg.norm(subject_path(rec, demo).positions, axis=1))


def test_mixed_demo_segments_are_mapped_by_progress():
    segs = [{"style": "follow", "start": 0, "end": 20},
            {"style": "orbiting", "start": 20, "end": 41, "transition": [14, 26]}]
    out = judged_segments(segs, 41, 41)
    assert [s for s, _ in out] == ["follow", "orbiting"]
    assert np.array_equal(out[0][1], np.arange(0, 14)) and np.array_equal(out[1][1], np.arange(26, 41))
    half = judged_segments(segs, 41, 21)  # a flight of half the frames: same relative progress
    assert half[0][1][0] == 0 and half[0][1][-1] == 6 and half[1][1][0] == 13 and half[1][1][-1] == 20
    # a blend that covers nearly all of a segment: its labelled frames are judged
    short = [{"style": "follow", "start": 0, "end": 20}, {"style": "orbiting", "start": 20, "end": 24,
                                                          "transition": [3, 23]}]
    assert np.array_equal(judged_segments(short, 24, 24)[1][1], np.arange(20, 24))


def test_summary_and_per_style_rates_known_answers():
    def row(*passed, **kw):
        styles = kw.get("styles", ["orbiting"] * len(passed))
        base = {k: 0.0 for k in ("position_error_px", "size_error", "orientation_error_deg", "flow_epe", "bg_epe_px",
                                 "lost_fraction", "centre_offset_px", "min_distance_m", "safety_violations",
                                 "jerk_rms", "hover_fraction", "step_ms")}
        return base | {"style_segments": [{"style": s, "passed": p} for s, p in zip(styles, passed)],
                       "style_success": float(np.mean(passed)), "path_error": 0.5, "path_azimuth_deg": 10.0,
                       "path_elevation_deg": 1.0, "path_distance_ratio": 1.2, "path_size": 0.01,
                       "lost_vs_demo": 0.1}
    scored = {"orbiting": {"a": row(True), "b": row(False)}, "follow": {"a": row(False, styles=["follow"]),
                                                                      "b": row(True, styles=["follow"])},
              "follow+orbiting": {"a": row(True, False, styles=["follow", "orbiting"]),
                                  "b": row(True, True, styles=["follow", "orbiting"])}}
    s = summarise(scored, ["a", "b"])
    assert s["a"]["style_success"] == pytest.approx((1 + 0 + 0.5) / 3) and s["b"]["style_success"] == pytest.approx(2 / 3)
    assert s["a"]["style_success_single"] == 0.5 and s["a"]["style_success_mixed"] == 0.5
    assert s["b"]["style_success_mixed"] == 1.0 and s["a"]["path_error"] == 0.5
    assert s["a"]["lost_vs_demo"] == pytest.approx(0.1)
    assert "judge_success" not in s["a"]  # no learned judge: no judge numbers
    by = style_success_by_style(scored, ["a", "b"])
    assert by["a"]["orbiting"] == 1.0 and by["a"]["follow"] == 0.0 and by["a"]["mixed"] == 0.5
    assert by["a"]["n"] == {"orbiting": 1, "follow": 1, "mixed": 2, "all": 3}


class ConstantJudge(torch.nn.Module):
    """A style extractor's forward signature that always calls a clip `style`."""

    def __init__(self, style):
        super().__init__()
        self.k = STYLE_NAMES.index(style)
        self.n = len(STYLE_NAMES)

    def forward(self, fg_snippets, bg_snippets, snippet_mask):
        out = torch.zeros(fg_snippets.shape[0], self.n)
        out[:, self.k] = 1.0 + 0 * fg_snippets.sum()
        return out


def test_learned_judge_and_its_agreement():
    _, _, rec = _demo_and_scene("orbiting", 3)
    n = len(rec.positions)
    segs = [("follow", np.arange(0, n // 2)), ("orbiting", np.arange(n // 2, n))]
    assert judge_clip(ConstantJudge("orbiting"), rec, segs) == ["orbiting", "orbiting"]
    assert judge_clip(torch.jit.script(ConstantJudge("fly-by")), rec, segs[:1]) == ["fly-by"]
    rows = [{"style": "follow", "passed": False}, {"style": "orbiting", "passed": True}]
    j = judge_scores(["orbiting", "orbiting"], rows)
    assert j == {"judge_styles": ["orbiting", "orbiting"], "judge_success": 0.5, "judge_agreement": 1.0}
    assert judge_scores(["follow", "follow"], rows)["judge_agreement"] == 0.0


@pytest.mark.slow
def test_calibration_pass_rates(tmp_path):
    """Issue #17's calibration: the scripted expert passes >= 95 % of the demos, the follow controller
    <= 35 % (4 demos per style and 4 mixed demos, 6 s at 160x120; minutes on 2 cores)."""
    from mimicam.eval.flight.task import calibrate

    res = calibrate(tmp_path, seeds=range(4))
    print(res["table_md"])
    assert res["pass_rate"]["expert"]["all"] >= 0.95
    assert res["pass_rate"]["follow"]["all"] <= 0.35 and res["pass_rate"]["follow"]["follow"] >= 0.5


def test_expert_labels_fly_the_style_only_with_the_framed_chain():
    """The onboard chain with a perfect predictor (the expert's own labels): the size-only camera-motion
    estimation of the thesis under its 1.5 m/s planner cannot fly a fly-by or a fly-through; with framing,
    coasting and the demo drone's limits it does (known answers on this scene; orbits still drift in
    radius on some scenes, README)."""
    thesis = {"framing_weight": 0.0, "coast": False, "planner": {"v_max": 1.5, "a_max": 2.5}}
    framed = {"framing_weight": 4.0, "coast": True, "planner": {"v_max": None, "a_max": None}}
    for style in ("fly-by", "fly-through"):
        scene = make_scene([style], 3, SECONDS, W, H, speed_max=1.4, name=style, spec=SPEC)
        expert_rec = fly(scene, None, keep_frames=False)
        got = {}
        for name, onboard in (("thesis", thesis), ("framed", framed)):
            pol = make_policy("expert-labels", scene, expert_rec, {}, 0.25, None, {}, {}, onboard, expert_rec)
            got[name], _ = _score(pol, scene, scene, expert_rec)
        assert got["framed"]["style_success"] == 1.0, (style, got["framed"]["style_segments"])
        assert got["thesis"]["style_success"] == 0.0, (style, got["thesis"]["style_segments"])


def test_expert_labels_with_the_demo_gimbal_target_keep_the_labelled_flights_framing():
    """gimbal_target=demo: expert-labels keeps the subject where the labelled flight has it, as a learned
    policy keeps the demo's framing; with the predicted target its framing drifts off (known answer on this
    orbit: up to 16 % of the width, against under 5 %)."""
    from mimicam.eval.flight.task import configured_onboard

    scene = make_scene(["orbiting"], 3, 6.0, W, H, speed_max=1.4, name="orbit", spec=SPEC)
    expert_rec = fly(scene, None, keep_frames=False, features=False)
    dx = {}
    for target in ("predicted", "demo"):
        onboard = configured_onboard() | {"gimbal_target": target}
        pol = make_policy("expert-labels", scene, expert_rec, {}, 0.25, None, {}, {}, onboard, expert_rec)
        rec = fly(scene, pol, keep_frames=False)
        dx[target] = np.nanmax(np.abs(np.asarray(rec.screen_xy)[:, 0] - np.asarray(expert_rec.screen_xy)[:, 0])) / W
    assert dx["demo"] < 0.06 < 0.12 < dx["predicted"], dx


def test_compare_policies_pairs_demos_and_reads_the_verdict_from_the_interval():
    from mimicam.eval.flight.score import compare_policies

    scored = {f"d{i}": {"dagger": {"style_success": 1.0, "path_error": 0.2 + 0.01 * i},
                        "follow": {"style_success": 0.0, "path_error": 0.2 + 0.01 * i},
                        "proposed": {"skipped": "no model"}} for i in range(8)}
    out = compare_policies(scored)
    assert {(c["policy_a"], c["policy_b"]) for c in out} == {("dagger", "follow")}  # skipped: not compared
    by = {c["key"]: c for c in out}
    assert by["style_success"]["diff"] == 1.0 and by["style_success"]["verdict"] == "higher"
    assert by["path_error"]["diff"] == 0.0 and by["path_error"]["verdict"] == "not separable"
    assert by["style_success"]["n_clips"] == 8


# ------------------------------------------------------------- subjects drawn like the training clips
def test_without_bvh_files_a_seed_gives_the_procedural_scene(tmp_path):
    """The BVH draw has its own random stream: no files, or a share of 0, leave every other draw as it was."""
    world = {"texture_size": 256, "n_objects": 12}
    none = scene_spec({"world": world, "motions": {"bvh_dir": str(tmp_path)}})
    zero = scene_spec({"world": world, "motions": {"bvh_files": [str(tmp_path / "never_read.bvh")], "bvh_fraction": 0.0}})
    assert none.motions["bvh_files"] == [] and none.motions["bvh_fraction"] == 0.4
    for style in ("orbiting", "follow"):
        a = make_scene([style], 4, SECONDS, W, H, speed_max=1.4, spec=none)
        b = make_scene([style], 4, SECONDS, W, H, speed_max=1.4, spec=zero)
        assert a.motion.kind == b.motion.kind and not a.motion.kind.startswith("bvh:")
        np.testing.assert_array_equal(a.motion.body, b.motion.body)
        np.testing.assert_array_equal(a.expert.positions, b.expert.positions)


@pytest.fixture(scope="module")
def mocap():
    from mimicam.datasets.synthetic.generate import default_bvh_dir

    if not any(default_bvh_dir().glob("*.bvh")):
        pytest.skip(f"no BVH files in {default_bvh_dir()} (../shared/data/mocap beside the clone)")
    return default_bvh_dir()


def test_flight_scenes_draw_bvh_subjects_and_the_score_still_calibrates(mocap):
    """With BVH files a scene may animate a CMU walker (here every one does): the flight scene avoids the demo's
    file, the scripted expert passes every style's demo and the follow controller fails the orbit."""
    spec = scene_spec({"world": {"texture_size": 256, "n_objects": 12},
                       "motions": {"bvh_dir": str(mocap), "bvh_fraction": 1.0}})
    default = scene_spec({"motions": {"bvh_dir": str(mocap)}})
    assert default.motions["bvh_fraction"] == 0.4 and len(default.motions["bvh_files"]) >= 2
    for style in STYLE_NAMES:
        demo = make_scene([style], 20, 6.0, W, H, name=f"demo {style}", spec=spec)
        scene = make_scene([style], 21, 6.0, W, H, avoid_motion=demo.motion.kind.split("/")[0], speed_max=1.4,
                           name=style, spec=spec)
        assert demo.motion.kind.startswith("bvh:") and scene.motion.kind.startswith("bvh:"), style
        assert scene.motion.kind.split("/")[0] != demo.motion.kind.split("/")[0]
        demo_rec = fly(demo, None, keep_frames=False)
        expert, _ = _score(None, demo, scene, demo_rec)
        assert expert["style_success"] == 1.0, (style, demo.motion.kind, scene.motion.kind, expert["style_segments"])
        if style == "orbiting":
            follow, _ = _score(make_policy("follow", scene, demo_rec, {}, 0.25, None, FOLLOW, {}), demo, scene, demo_rec)
            assert follow["style_success"] == 0.0

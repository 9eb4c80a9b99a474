"""Closed-loop simulated flights (eval/flight/: scene, sim, baselines, fly, score, models, task) at a small
size with tiny stand-in TorchScript models exported through the real exporter and loaded by the onboard
OneShotPolicy."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mimicam.core.run_log import RunLogger
from mimicam.datasets.geometry import STYLE_NAMES, intrinsics
from mimicam.eval.flight import models as M
from mimicam.eval.flight.baselines import BestViewBaseline, FollowBaseline, best_view_direction
from mimicam.eval.flight.fly import ALL_POLICIES, LearnedPolicy, fly, smoothed_size
from mimicam.eval.flight.scene import SYNTHETIC_CONFIG, make_scene, scene_spec
from mimicam.eval.flight.score import open_loop_errors, path_metrics, score, screen_errors
from mimicam.eval.flight.sim import DroneLimits, FlightError, FlightRecord, SimDrone
from mimicam.eval.flight.task import run
from mimicam.eval.main import CONFIG_DIR
from mimicam.eval.report import write_report
from mimicam.export.runtime.minsnap import hover
from mimicam.export.runtime.policy import OneShotPolicy

W, H = 160, 120
SECONDS = 3.0  # the shortest clip an orbit of >= 95° fits in within the drone limits
#: procedural subjects, so the known answers do not depend on whether ../shared's BVH files sit beside the clone
PROCEDURAL = {"motions": {"bvh_fraction": 0.0}}


@pytest.fixture(scope="module")
def models(flight_models):
    return flight_models


@pytest.fixture(scope="module")
def flown(models, tmp_path_factory):
    """Every style (and one mixed demo) flown by the stand-in policy and the follow baseline."""
    run_dir = tmp_path_factory.mktemp("flight_run")
    torch.set_num_threads(1)
    with RunLogger(run_dir, name="eval_flight") as log:
        metrics = run(run_dir=run_dir, log=log, styles=STYLE_NAMES, mixed=[["follow", "orbiting"]],
                      policies=["proposed", "duan", "follow"], style_ckpt=models["style"],
                      motion_ckpt=models["motion"], seconds=SECONDS, width=W, height=H, progress=False,
                      scene=PROCEDURAL)
    return run_dir, metrics


def _numbers(x):
    if isinstance(x, dict):
        for k, v in x.items():
            if k != "series":
                yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


def test_every_style_flies_with_sane_numbers(flown):
    _, m = flown
    assert set(m["demos"]) == set(STYLE_NAMES) | {"follow+orbiting"}
    half_diag = 0.5 * math.hypot(W, H)
    radius = scene_spec().limits.safety_distance
    for demo, per in m["demos"].items():
        sc = per["_scene"]  # a new scene: other seed, other subject motion
        assert sc["flight_seed"] != sc["demo_seed"]
        assert sc["demo_motion"].split("/")[0] != sc["flight_motion"].split("/")[0], demo
        for pol in ("proposed", "follow"):
            r = per[pol]
            nums = list(_numbers(r))
            assert nums and all(math.isfinite(v) for v in nums), (demo, pol)
            assert len(r["series"]["position_error_px"]) == per["_scene"]["n_frames"]
            assert (r["safety_violations"] > 0) == (r["min_distance_m"] < radius), (demo, pol)
            assert r["step_ms"] > 0
        # no duan predictor given with an exported style extractor: skipped, saying what to pass
        assert "duan_ckpt=" in per["duan"]["skipped"] and set(per["duan"]) == {"skipped"}
        # the follow controller keeps the subject on screen, near the centre
        f = per["follow"]
        assert f["lost_fraction"] == 0.0, demo
        assert f["min_distance_m"] >= radius - 0.15 and f["safety_violations"] == 0, (demo, f["min_distance_m"])
        assert f["centre_offset_px"] < 0.25 * half_diag, (demo, f["centre_offset_px"])
        assert f["position_error_px"] < half_diag, demo
    assert set(m["summary"]) == {"proposed", "follow"}


def test_outputs_video_table_report(flown):
    run_dir, m = flown
    out = run_dir / "flight"
    cap = cv2.VideoCapture(str(out / "orbiting.mp4"))
    n, ok, frame = 0, True, None
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frame, n = f, n + 1
    cap.release()
    assert n == m["demos"]["orbiting"]["_scene"]["n_frames"]
    assert frame.shape == (H, 3 * W, 3)  # demo | proposed | follow
    table = (out / "table.md").read_text()
    assert table.count("\n") >= 2 * len(m["demos"]) and "| orbiting | follow |" in table
    assert "| orbiting | duan | — |" in table and f"| in {scene_spec().limits.safety_distance:g} m |" in table
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["summary"]["follow"]["position_error_px"] == pytest.approx(
        np.mean([saved["demos"][d]["follow"]["position_error_px"] for d in saved["demos"]]))
    for rel in saved["plots"].values():
        assert (run_dir / rel).stat().st_size > 1000
    assert (run_dir / "eval_flight.rrd").stat().st_size > 10_000  # the 3D paths were logged
    text = write_report(run_dir).read_text()
    assert "Closed-loop flight" in text and "| orbiting | follow |" in text and "| follow | " in text


def test_imitation_score_in_metrics_table_and_plots(flown, models):
    """Issue #17: style success, subject-frame path error and lost fraction relative to the demo per
    (demo, policy) and in the summary, the learned judge (the exported extractor the policies fly with),
    the table's columns and the top-view plot."""
    run_dir, m = flown
    for pol in ("proposed", "follow"):
        s = m["summary"][pol]
        assert all(math.isfinite(s[k]) for k in ("style_success", "path_error", "lost_vs_demo", "judge_agreement"))
        assert 0 <= s["style_success"] <= 1 and s["path_error"] >= 0
        for demo, per in m["demos"].items():
            r = per[pol]
            assert len(r["style_segments"]) == (2 if "+" in demo else 1), demo
            assert [x["style"] for x in r["style_segments"]] == demo.split("+")
            assert r["style_success"] == np.mean([x["passed"] for x in r["style_segments"]])
            assert r["lost_vs_demo"] == pytest.approx(r["lost_fraction"] - r["demo_lost_fraction"])
            assert len(r["judge_styles"]) == len(r["style_segments"]) and set(r["judge_styles"]) <= set(STYLE_NAMES)
        assert m["style_success_by_style"][pol]["n"]["mixed"] == 2
    assert m["judge"]["extractor"] == models["style"] and "demo_judged" in m["demos"]["orbiting"]["_scene"]
    assert m["style_thresholds"]["orbit_sweep_deg"] == 90.0
    for col in ("| style ok |", "| path err |", "| lost − demo |", "| judge ok |"):
        assert col in m["table_md"], col
    assert "| follow | " in m["table_md"].split("Style success")[1]
    assert (run_dir / m["plots"]["subject_frame_paths"]).stat().st_size > 1000


def _scene(style="follow", seed=11):
    return make_scene([style], seed, SECONDS, W, H, spec=scene_spec(PROCEDURAL))


def test_nan_model_output_hovers(models):
    scene = _scene()
    pol = OneShotPolicy(models["style"], models["nan"], scene.K, scene.size, dt=0.25,
                        subject_height=scene.motion.height)
    rng = np.random.default_rng(0)
    learned = LearnedPolicy(pol, rng.normal(size=(12, 6)).astype(np.float32),
                              rng.normal(size=(12, 128)).astype(np.float32))
    rec = fly(scene, learned, keep_frames=False)
    assert len(rec.status) == (scene.n_frames + 2) // 3
    assert all(s == "hover:nan" for s in rec.status), set(rec.status)
    p = np.asarray(rec.positions)
    # it starts at the scripted camera's speed, brakes to a stop and holds the pose
    v0 = float(np.linalg.norm(scene.expert.positions[1] - scene.expert.positions[0])) * scene.fps
    a_max = scene.spec.limits.a_max
    assert np.abs(p[-1] - p[-6]).max() < 1e-3
    assert np.linalg.norm(p - p[0], axis=1).max() <= v0**2 / a_max + v0 * 0.25 + 1e-6
    assert path_metrics(rec, scene.fps)["hover_fraction"] == 1.0


def test_open_loop_errors_match_an_independent_computation(models):
    """A predictor that always says (0, 0, 0, 0, 0, 1, 0.25): its one-step errors along the expert's
    flight are |ω_label|, the angle of the label direction to +z and |s_label - 0.25|."""
    from mimicam.datasets.labels import camera_motion_labels

    scene = _scene("orbiting", seed=3)
    expert = fly(scene, None, keep_frames=False)
    pol = OneShotPolicy(models["style"], models["motion"], scene.K, scene.size, subject_height=scene.motion.height)
    fg, bg = np.asarray(expert.fg, np.float32), np.asarray(expert.bg_motion, np.float32).reshape(-1, 128)
    e = open_loop_errors(LearnedPolicy(pol, fg, bg), expert, scene.fps, H)
    k = expert.sampled
    lab = camera_motion_labels(np.stack([expert.R_c2w[i] for i in k]), np.stack([expert.positions[i] for i in k]),
                               np.arange(len(k)) * 0.25, fg[:, 3] * H, H)[8:]  # targets of steps 7..D-2
    assert e["open_loop_omega"] == pytest.approx(np.linalg.norm(lab[:, :3], axis=1).mean(), rel=1e-5)
    assert e["open_loop_direction"] == pytest.approx(np.arccos(np.clip(lab[:, 5], -1, 1)).mean(), rel=1e-4)
    assert e["open_loop_scale"] == pytest.approx(np.abs(lab[:, 6] - 0.25).mean(), rel=1e-4)
    assert e["open_loop_omega"] > 0.05  # an orbit turns: the fixed predictor is measurably wrong


def test_constant_policy_flies_the_chain_with_its_input_motion(models, tmp_path):
    """`constant`: the onboard chain with the constant-motion predictor, which returns a_t as a_{t+1}."""
    got = M.resolve_models(models["style"], None, None, ckpt_root=None, export_dir=tmp_path, policies=("constant",))
    style_pt, motion_pt = got["constant"]
    assert style_pt == models["style"] and Path(motion_pt).is_file()
    scene = _scene()
    pol = OneShotPolicy(style_pt, motion_pt, scene.K, scene.size, subject_height=scene.motion.height)
    rng = np.random.default_rng(0)
    pol.set_demo(rng.normal(size=(2, 8, 6)), rng.normal(size=(2, 8, 128)))
    a = np.array([0.1, -0.2, 0.05, 0.6, 0.0, 0.8, 0.3])
    out = pol.predict_motion(rng.normal(size=(8, 6)), rng.normal(size=(8, 128)), a, a * 0.5)
    assert np.allclose(out, a, atol=1e-6)


def test_unknown_demo_segmentation_is_refused(tmp_path):
    with pytest.raises(FlightError, match="demo_segments"):
        run(run_dir=tmp_path, policies=["follow"], demo_segments="oracle")


def test_safety_sphere_forced_and_counted():
    scene = _scene("follow", seed=5)
    # a follow controller told to come within 0.5 m: the planner must refuse to enter the 2 m sphere
    pol = FollowBaseline(scene.K, scene.size, 0.25, scene.motion.height, distance=0.5, height=0.0)
    rec = fly(scene, pol, keep_frames=False)
    m = path_metrics(rec, scene.fps)
    assert m["min_distance_m"] >= 2.0 - 0.25, m
    # violations are frames with the camera inside the sphere, counted at the render rate
    fake = FlightRecord(positions=[np.array([d, 0.0, 0.0]) for d in (5.0, 1.5, 1.9, 2.0, 2.5)],
                        subject_centre=[np.zeros(3)] * 5)
    m = path_metrics(fake, 12.0)
    assert m["safety_violations"] == 2 and m["min_distance_m"] == pytest.approx(1.5)


def test_time_normalised_errors_are_zero_for_the_same_flight():
    a = FlightRecord(screen_xy=[np.array([10.0 + i, 20.0]) for i in range(9)], box_h=list(np.linspace(10, 30, 9)),
                     orientation=list(np.linspace(-1, 1, 9)))
    b = FlightRecord(screen_xy=[a.screen_xy[i] for i in range(0, 9, 2)], box_h=a.box_h[::2],
                     orientation=a.orientation[::2])  # same flight at half the frame count
    e = screen_errors(b, a, (W, H))
    assert np.allclose(e["position_error_px"], 0) and np.allclose(e["size_error"], 0)
    assert np.allclose(e["orientation_error_deg"], 0)
    lost = FlightRecord(screen_xy=[np.full(2, np.nan)] * 5, box_h=[0.0] * 5, orientation=[0.0] * 5)
    e = screen_errors(lost, a, (W, H))
    assert e["lost"].all() and np.allclose(e["position_error_px"], 0.5 * math.hypot(W, H))


def test_sim_drone_respects_physical_limits():
    lim = DroneLimits.from_limits(scene_spec().limits)
    drone = SimDrone(np.array([0.0, 0.0, 1.0]), 0.0, 0.0, lim)
    far = hover(np.array([40.0, 0.0, -5.0, 0.0]), "test", 10.0)  # a goal far away and below ground
    speeds, accs = [], []
    for _ in range(120):
        drone.advance(far, 0.0, 1 / 12, None)
        speeds.append(np.linalg.norm(drone.v))
        accs.append(np.linalg.norm(drone.a))
        assert drone.p[2] >= lim.min_height - 1e-9
    assert max(speeds) <= lim.v_max + 1e-9 and max(accs) <= lim.a_max + 1e-9
    assert max(speeds) > 0.9 * lim.v_max  # it does accelerate to the limit


def test_best_view_direction_and_skip():
    # a T-pose in the plane x = 0 (arms along y, body along z): best view along ±x
    ys = [0, 0, 0, 0.2, -0.2, 0.5, -0.5, 0.8, -0.8, 0.1, -0.1, 0.1, -0.1]
    zs = [1.8, 1.7, 1.0, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 0.5, 0.5, 0.05, 0.05]
    kp = np.stack([np.zeros(13), ys, zs], 1) + np.random.default_rng(0).normal(0, 0.005, (13, 3))
    d, lam = best_view_direction(kp)
    assert abs(d[0]) > 0.99 and lam[1] / lam[2] > 1.5
    line = np.stack([np.zeros(13), np.zeros(13), np.linspace(0, 1.8, 13)], 1)
    line[:12, :2] += 0.01 * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]] * 3)  # no plane: λ2 = λ3
    assert best_view_direction(line)[0] is None
    pol = BestViewBaseline(intrinsics(W, H, 70.0), (W, H), 0.25, r0=3.0, k=0.4)
    goal = pol.goal(np.array([5.0, 0.0, 2.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                    {"keypoints3d": kp})
    assert np.linalg.norm(goal - [0, 0, 1.0]) == pytest.approx(3.0 * 1.4, rel=1e-6)  # r = r0 (1 + k v)
    assert goal[0] > 0  # stays on the camera's side


def test_config_composes_with_debug_sizes():
    from hydra.utils import get_method

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=["debug=default", "task=flight"])
    f = cfg.tasks.flight
    assert f._target_ == "mimicam.eval.flight.task.run" and get_method(f._target_) is run
    assert "train_missing" not in f  # evaluation trains nothing
    assert (f.seconds, f.width, f.height, f.fps, f.dataset_fps) == (3.0, 320, 240, 12, 4)
    # every policy by default except `dagger`, which needs its rollouts and retraining first (demo.dagger)
    assert list(f.policies) == [p for p in ALL_POLICIES if p not in ("dagger", "demo-labels")]
    assert f.style_ckpt is None and f.duan_ckpt is None
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=["task=flight", "+style_ckpt=/m/style.pt", "+motion_ckpt=/m/mp.pt"])
    assert (cfg.tasks.flight.style_ckpt, cfg.tasks.flight.motion_ckpt) == ("/m/style.pt", "/m/mp.pt")
    # the scenes' synthetic config overridden from the command line, the rollouts' too (they read the flight's)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=["task=flight", "+tasks.flight.scene.motions.bvh_fraction=0"])
    assert cfg.tasks.flight.scene.motions.bvh_fraction == 0
    assert scene_spec(cfg.tasks.flight.scene).motions["bvh_fraction"] == 0.0 and f.scene == {}


# ----------------------------------------------------------------------------------- known answers
def test_expert_in_its_own_demo_scene_scores_zero():
    """The demo flown again (the scripted camera in the demo's own scene) is the demo: every comparison is 0."""
    scene = _scene("orbiting", seed=3)
    demo, again = fly(scene, None, keep_frames=False), fly(scene, None, keep_frames=False)
    r = score(again, demo, scene.size, scene.fps)
    for k in ("position_error_px", "size_error", "orientation_error_deg", "flow_epe", "bg_epe_px", "lost_fraction"):
        assert r[k] == 0.0, (k, r[k])
    assert r["hover_fraction"] == 0.0 and r["statuses"] == {}  # no decisions: nothing hovered
    # the expert's jerk is the scripted path's own: third differences of its positions at the render rate
    j = np.linalg.norm(np.diff(scene.expert.positions, n=3, axis=0), axis=1) * scene.fps**3
    assert r["jerk_rms"] == pytest.approx(np.sqrt(np.mean(j**2)), rel=1e-9) and r["jerk_rms"] > 0


def test_jerk_and_orientation_known_answers():
    # x(t) = j t³ / 6 has jerk j everywhere: third differences at the frame rate give it exactly
    fps, jerk = 12.0, 3.5
    t = np.arange(20) / fps
    path = FlightRecord(positions=[np.array([jerk * ti**3 / 6, 1.0, 2.0]) for ti in t],
                        subject_centre=[np.array([-10.0, 0.0, 0.0])] * len(t))
    m = path_metrics(path, fps)
    assert m["jerk_rms"] == pytest.approx(jerk, rel=1e-6) and m["jerk_max"] == pytest.approx(jerk, rel=1e-6)
    steady = FlightRecord(positions=[np.array([2.0 * ti, 0.0, 1.0]) for ti in t], subject_centre=[np.zeros(3)] * 20)
    assert path_metrics(steady, fps)["jerk_rms"] == pytest.approx(0.0, abs=1e-9)  # constant velocity
    # orientation errors wrap: +90° and +270° are both 90° off, +360° is no error
    base = np.linspace(-1.0, 1.0, 5)
    demo = FlightRecord(screen_xy=[np.array([50.0, 50.0])] * 5, box_h=[20.0] * 5, orientation=list(base))
    for offset, want in ((np.pi / 2, 90.0), (3 * np.pi / 2, 90.0), (2 * np.pi, 0.0), (np.pi, 180.0)):
        flown = FlightRecord(screen_xy=demo.screen_xy, box_h=demo.box_h, orientation=list(base + offset))
        assert np.allclose(screen_errors(flown, demo, (W, H))["orientation_error_deg"], want), offset


# ------------------------------------------------------------------------ scenes read the dataset config
def test_scenes_use_the_synthetic_dataset_config():
    cfg = OmegaConf.load(SYNTHETIC_CONFIG)
    spec = scene_spec()
    assert spec.subject_height == tuple(cfg.subject_height) and spec.hfov_deg == cfg.hfov_deg
    assert (spec.limits.v_max, spec.limits.a_max, spec.limits.safety_distance, spec.limits.min_height) == (
        cfg.limits.v_max, cfg.limits.a_max, cfg.limits.safety_distance, cfg.limits.min_height)
    assert spec.transition_seconds == cfg.transition_seconds and spec.world["n_objects"] == cfg.world.n_objects
    lim = DroneLimits.from_limits(spec.limits)
    assert (lim.v_max, lim.a_max) == (cfg.limits.v_max, cfg.limits.a_max)
    scene = _scene("follow", seed=5)
    assert cfg.subject_height[0] <= scene.motion.height <= cfg.subject_height[1]
    assert spec.motions["bvh_fraction"] == cfg.motions.bvh_fraction
    assert scene.spec == scene_spec(PROCEDURAL) and np.allclose(scene.K, intrinsics(W, H, cfg.hfov_deg))
    # the safety sphere follows the config: a 10 m sphere counts every frame of a 5 m path
    wide = scene_spec({"limits": {"safety_distance": 10.0}})
    assert wide.limits.safety_distance == 10.0 and spec.limits.safety_distance == cfg.limits.safety_distance
    fake = FlightRecord(positions=[np.array([5.0, 0.0, 0.0])] * 4, subject_centre=[np.zeros(3)] * 4)
    assert path_metrics(fake, 12.0, wide.limits.safety_distance)["safety_violations"] == 4
    assert path_metrics(fake, 12.0)["safety_violations"] == (4 if cfg.limits.safety_distance > 5.0 else 0)


# ------------------------------------------------------------------- models: found, never trained
def _run(path, recipe, variant, seed, heldout=(), style_ckpt=None):
    return {"path": str(path), "ckpt": str(path) + "/step_1", "model": {}, "config": {},
            "run": {"recipe": recipe, "variant": variant, "heldout_styles": list(heldout), "seed": seed,
                    "dataset": {}, "style_ckpt": None if style_ckpt is None else str(style_ckpt)}}


@pytest.fixture
def fake_root(tmp_path, monkeypatch):
    """A checkpoint root as find_runs reports it; exporting is replaced by naming the .pt it would write."""
    from mimicam.eval import runs as R

    r = tmp_path
    listed = [_run(r / "style_s1", "style", "fg_bg_att", 1), _run(r / "style_s0", "style", "fg_bg_att", 0),
              _run(r / "style_held", "style", "fg_bg_att", 0, heldout=[2]),
              _run(r / "style_fg", "style", "fg_only", 0),
              _run(r / "motion_other", "motion", "proposed", 0, style_ckpt=r / "style_s1"),
              _run(r / "motion_s0", "motion", "proposed", 3, style_ckpt=r / "style_s0"),
              _run(r / "duan_s1", "motion", "duan", 1, style_ckpt=r / "style_s0"),
              _run(r / "duan_held", "motion", "duan", 0, heldout=[1], style_ckpt=r / "style_s0")]
    calls = []
    monkeypatch.setattr(R, "find_runs", lambda root, recipe=None: [
        x for x in listed if str(root) == str(r) and (recipe is None or x["run"]["recipe"] == recipe)])
    monkeypatch.setattr(M, "export_if_needed", lambda p, out, name, which=None: calls.append(p) or f"{p}.pt")
    return r, listed, calls


def test_models_found_by_identity(fake_root):
    r, _, _ = fake_root
    got = M.resolve_models(None, None, None, ckpt_root=str(r), export_dir=r / "export")
    # style: fg_bg_att, no held-out style, lowest seed; motion: trained on that extractor (not the lowest seed)
    assert got["_style_ckpt"] == str(r / "style_s0")
    assert got["proposed"] == (f"{r / 'style_s0'}.pt", f"{r / 'motion_s0'}.pt")
    assert got["duan"] == (f"{r / 'style_s0'}.pt", f"{r / 'duan_s1'}.pt")
    # given paths win over what the root holds
    got = M.resolve_models(str(r / "style_s1"), None, "/given/duan", ckpt_root=str(r), export_dir=r)
    assert got["proposed"][1] == f"{r / 'motion_other'}.pt" and got["duan"][1] == "/given/duan.pt"


def test_motion_not_trained_on_the_style_falls_back_with_a_warning(fake_root, capsys):
    r, listed, _ = fake_root
    del listed[5]  # motion_s0: no proposed run left on style_s0
    got = M.resolve_models(None, None, None, ckpt_root=str(r), export_dir=r)
    assert got["proposed"][1] == f"{r / 'motion_other'}.pt"
    assert "warning" in capsys.readouterr().err


def test_missing_models_are_skipped_with_the_command_that_makes_them(fake_root, tmp_path):
    r, listed, calls = fake_root
    empty = tmp_path / "empty"
    got = M.resolve_models(None, None, None, ckpt_root=str(empty), export_dir=r)
    assert set(got) == {"proposed", "duan", "dagger", "literal"} and not calls  # nothing exported, nothing trained
    for m in ("proposed", "duan", "dagger", "literal"):
        assert "mimicam-train recipe=style model=style_fg_bg_att seed=0" in got[m]
        assert f"ckpt_dir={empty}/style/fg_bg_att/seed_0" in got[m]
    assert "ckpt=checkpoints" in M.resolve_models(None, None, None, ckpt_root=None, export_dir=r)["proposed"]
    listed[:] = [x for x in listed if x["run"]["variant"] != "duan"]
    got = M.resolve_models(None, None, None, ckpt_root=str(r), export_dir=r)
    assert isinstance(got["proposed"], tuple)
    assert "mimicam-train recipe=motion model=motion_predictor_duan seed=0" in got["duan"]
    assert "model=motion_predictor_literal seed=0" in got["literal"]  # the thesis-literal network
    # the DAgger predictor: rollouts first, then the proposed network trained with them
    assert "task=rollouts" in got["dagger"] and "model=motion_predictor_dagger" in got["dagger"]
    assert "recipe.data.extra_roots=[<rollouts>]" in got["dagger"]
    only = M.resolve_models(None, None, None, ckpt_root=str(r), export_dir=r, policies=("proposed",))
    assert set(only) == {"proposed", "_style_ckpt"}
    assert f"ckpt_dir={r}/motion/duan/seed_0 recipe.data.style_ckpt={r / 'style_s0'}" in got["duan"]



def test_repeats_fly_new_scenes_per_demo(tmp_path):
    m = run(run_dir=tmp_path, styles=["follow"], mixed=[], policies=["expert"], seconds=3.0, width=160, height=120,
            repeats=2, video=False, progress=False, scene=PROCEDURAL)
    assert list(m["demos"]) == ["follow", "follow #1"] and m["config"]["n_demos"] == 2
    seeds = [m["demos"][d]["_scene"]["flight_seed"] for d in m["demos"]]
    assert len(set(seeds)) == 2
    assert m["style_success_by_style"]["expert"]["n"]["follow"] == 2
    with pytest.raises(FlightError, match="repeats"):
        run(run_dir=tmp_path, styles=["follow"], mixed=[], policies=["expert"], repeats=0, video=False)


def test_workers_fly_the_same_demos_in_processes(tmp_path):
    kw = dict(styles=["follow", "super-dolly"], mixed=[], policies=["expert", "follow"], seconds=3.0, width=160,
              height=120, video=False, progress=False, scene=PROCEDURAL)
    one = run(run_dir=tmp_path / "one", **kw)
    two = run(run_dir=tmp_path / "two", workers=2, **kw)
    assert list(two["demos"]) == list(one["demos"]) == ["follow", "super-dolly"]  # demo order, not finish order
    for demo in one["demos"]:
        for pol in ("expert", "follow"):
            a, b = one["demos"][demo][pol], two["demos"][demo][pol]
            assert a["style_success"] == b["style_success"]
            assert a["position_error_px"] == pytest.approx(b["position_error_px"], abs=1e-9)


def test_expert_flight_without_features_keeps_poses_boxes_and_decisions():
    """fly(features=False), the labels-only expert flight of DAgger and expert-labels: the same poses, box
    heights and decision frames as the full flight, no features; a policy or kept frames are refused."""
    scene = _scene("orbiting", 3)
    full = fly(scene, None, 3, keep_frames=False)
    bare = fly(scene, None, 3, keep_frames=False, features=False)
    assert np.array_equal(np.asarray(full.positions), np.asarray(bare.positions))
    assert full.box_h == bare.box_h and full.sampled == bare.sampled and len(bare.sampled) > 0
    assert bare.fg == [] and bare.bg_motion == []
    with pytest.raises(FlightError, match="features=False"):
        fly(scene, None, 3, keep_frames=True, features=False)


def _ckpt(root, step, run=None, best=None):
    folder = root / f"step_{step:06d}"
    folder.mkdir(parents=True)
    block = {"recipe": "motion", "variant": "proposed", "heldout_styles": [], "seed": 0, "dataset": {},
             "style_ckpt": None}
    (folder / "config.json").write_text(json.dumps({"run": block | (run or {})}))
    (root / "last").write_text(folder.name)
    if best is not None:
        (root / "best").write_text(best)
    return folder


def test_learned_policies_embed_with_the_style_checkpoint_their_predictor_trained_on(tmp_path, capsys):
    """The style extractor flown is the folder recorded in the motion run (`style_checkpoint`), not the style
    run's best-validation checkpoint; runs without the field get the style root's `last` (what training
    loaded)."""
    style = tmp_path / "style"
    early = _ckpt(style, 32)
    late = _ckpt(style, 240)
    (style / "best").write_text(early.name)  # an early epoch validated best
    motion = tmp_path / "motion"
    _ckpt(motion, 860, {"style_checkpoint": str(late)}, best="step_000860")
    assert M.trained_with(str(motion), str(style)) == str(late)
    old = tmp_path / "motion_old"
    _ckpt(old, 10, {"style_ckpt": str(style)})
    assert M.trained_with(str(old), str(style)) == str(late)  # the root's last
    other = tmp_path / "other_style"
    elsewhere = _ckpt(other, 5)
    moved = tmp_path / "motion_moved"
    _ckpt(moved, 3, {"style_checkpoint": str(elsewhere)})
    assert M.trained_with(str(moved), str(style)) == str(elsewhere)
    assert "trained on the style extractor" in capsys.readouterr().err


def test_policies_fly_the_last_checkpoint_of_a_motion_run_not_its_best_validated(tmp_path, monkeypatch):
    """One-step validation favours a predictor that copies its input, so a motion run's `best` is an early
    epoch; the flight and the rollouts fly where training ended (as mimicam-export ships it)."""
    import mimicam.export.main as export_main

    style = tmp_path / "style"
    s_early, s_late = _ckpt(style, 10), _ckpt(style, 20)
    motion = tmp_path / "motion"
    _ckpt(motion, 94, {"style_checkpoint": str(s_early)})
    _ckpt(motion, 940, {"style_checkpoint": str(s_late)}, best="step_000094")
    assert M.trained_with(str(motion), str(style)) == str(s_late)
    seen = []
    monkeypatch.setattr(export_main, "export_checkpoint",
                        lambda p, exporter, out, name, which: seen.append((Path(p).name, which)) or f"{name}.pt")
    got = M.resolve_models(str(style), str(motion), None, ckpt_root=None, export_dir=tmp_path / "x",
                           policies=("proposed",))
    assert got["proposed"] == ("style_extractor.pt", "motion_proposed.pt")
    assert seen == [("step_000020", "last"), ("motion", "last")]
    assert M.export_if_needed(str(motion), tmp_path, "m", which="best") == "m.pt" and seen[-1] == ("motion", "best")


def test_smoothed_size_known_answers():
    """A geometric growth keeps its ratio inside the window; frames without a box are left out, and a
    stretch with none in reach is 0."""
    h = 0.2 * 1.05 ** np.arange(12)
    out = smoothed_size(h)
    np.testing.assert_allclose(out[3:-3] / h[3:-3], 1.0, rtol=1e-9)
    np.testing.assert_allclose(out[4:-3] / out[3:-4], 1.05, rtol=1e-9)
    gaps = np.array([0.2, np.nan, 0.2, 0.0, 0.2, np.nan, np.nan, np.nan, np.nan, np.nan])
    out = smoothed_size(gaps)
    np.testing.assert_allclose(out[:6], 0.2, rtol=1e-9)
    np.testing.assert_array_equal(out[-3:], 0.0)

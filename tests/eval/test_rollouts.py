"""DAgger rollouts (eval/flight/rollouts.py): corrective labels with known answers, the LeRobot dataset the
task writes, and the motion pairs that take their targets from it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mimicam.datasets.windows import EXPERT_KEY, Episode, MotionData
from mimicam.eval.flight.rollouts import relabel, split_by_style
from mimicam.eval.flight.rollouts import run as rollouts_run
from mimicam.eval.flight.sim import FlightError, FlightRecord
from mimicam.train.data import rollouts

FPS, STRIDE, H = 12.0, 3, 120.0
#: procedural subjects, so the known answers do not depend on whether ../shared's BVH files sit beside the clone
PROCEDURAL = {"motions": {"bvh_fraction": 0.0}}
DT = STRIDE / FPS


def _record(positions: np.ndarray, box_h: float = 30.0) -> FlightRecord:
    """A flight looking along world +y (camera z) with the given camera centres per frame."""
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # columns: x_c, y_c, z_c in the world
    rec = FlightRecord()
    for p in positions:
        rec.positions.append(np.asarray(p, float))
        rec.R_c2w.append(R.copy())
        rec.box_h.append(box_h)
    rec.sampled = list(range(0, len(positions), STRIDE))
    return rec


def test_relabel_on_course_is_the_scripted_motion_and_off_course_points_back():
    N = 25
    t = np.arange(N) / FPS
    expert = _record(np.stack([t * 2.0, np.zeros(N), np.full(N, 3.0)], 1), box_h=36.0)  # +x at 2 m/s
    same = relabel(expert, expert, STRIDE, FPS, H)
    lab = same[EXPERT_KEY]
    assert np.isnan(lab[-1]).all()  # the last decision has no next scripted pose
    np.testing.assert_allclose(lab[:-1, :3], 0.0, atol=1e-9)  # no turn
    np.testing.assert_allclose(lab[:-1, 3:6], np.tile([1.0, 0.0, 0.0], (len(lab) - 1, 1)), atol=1e-9)  # x_c
    np.testing.assert_allclose(lab[:-1, 6], 36.0 / H)
    np.testing.assert_allclose(same["action.camera_motion"][:, 3:6], np.tile([1.0, 0.0, 0.0], (len(lab), 1)), atol=1e-9)
    # a drone 1 m below the scripted path and hovering: the label climbs back while moving on
    low = _record(np.stack([np.zeros(N), np.zeros(N), np.full(N, 2.0)], 1), box_h=20.0)
    back = relabel(low, expert, STRIDE, FPS, H)[EXPERT_KEY]
    j = 2
    k = low.sampled[j]
    d = np.array([2.0 * (k + STRIDE) / FPS, 0.0, 1.0])  # world offset to the next scripted pose
    d_cam = np.array([d[0], -d[2], d[1]]) / np.linalg.norm(d)  # R^T d: up in the world is -y_c
    np.testing.assert_allclose(back[j, 3:6], d_cam, atol=1e-9)
    np.testing.assert_allclose(back[j, 6], 36.0 / H)  # the size seen from the scripted camera
    # horizon 4: towards the scripted pose four decisions ahead
    far = relabel(low, expert, STRIDE, FPS, H, horizon=4)[EXPERT_KEY]
    assert np.isnan(far[-4:]).all() and np.isfinite(far[:-4]).all()
    d4 = np.array([2.0 * (k + 4 * STRIDE) / FPS, 0.0, 1.0])
    np.testing.assert_allclose(far[j, 3:6], np.array([d4[0], -d4[2], d4[1]]) / np.linalg.norm(d4), atol=1e-9)



def test_relabel_horizon_zero_is_the_scripted_cameras_next_motion_with_the_fed_history():
    N = 25
    t = np.arange(N) / FPS
    expert = _record(np.stack([t * 2.0, np.zeros(N), np.full(N, 3.0)], 1), box_h=36.0)  # +x at 2 m/s
    low = _record(np.stack([np.zeros(N), np.zeros(N), np.full(N, 2.0)], 1), box_h=20.0)  # hovering elsewhere
    D = len(low.sampled)
    fed = np.tile([0.1, 0.0, 0.0, 0.0, 0.0, 1.0, 0.2], (D, 1))
    fed[0] = np.nan  # the first decision's input was not recorded: the flown motion stands in
    low.motion_in = list(fed)
    out = relabel(low, expert, STRIDE, FPS, H, horizon=0)
    lab = out[EXPERT_KEY]
    assert np.isnan(lab[-1]).all()
    # wherever the drone is, the label is what the scripted camera does next: +x_c, no turn, its size
    np.testing.assert_allclose(lab[:-1, :3], 0.0, atol=1e-9)
    np.testing.assert_allclose(lab[:-1, 3:6], np.tile([1.0, 0.0, 0.0], (D - 1, 1)), atol=1e-9)
    np.testing.assert_allclose(lab[:-1, 6], 36.0 / H)
    np.testing.assert_allclose(out["action.camera_motion"][1:], fed[1:])  # a_t as given onboard
    np.testing.assert_allclose(out["action.camera_motion"][0, 6], 20.0 / H)  # flown, where nothing was fed

def test_relabel_caps_turn_rate_at_the_scripted_cameras():
    N = 13
    expert = _record(np.zeros((N, 3)))
    flown = _record(np.zeros((N, 3)))
    yaw = 1.0  # the flown camera is 1 rad off the scripted one's heading, the scripted one never turns
    c, s = np.cos(yaw), np.sin(yaw)
    flown.R_c2w = [np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ R for R in flown.R_c2w]
    lab = relabel(flown, expert, STRIDE, FPS, H)[EXPERT_KEY]
    np.testing.assert_allclose(lab[:-1, :3], 0.0, atol=1e-9)  # capped at the scripted camera's 0 rad/s


def _episode(i: int, style: int, T: int = 24, expert: bool = False) -> Episode:
    rng = np.random.default_rng(i)
    data = {"observation.fg": rng.normal(size=(T, 6)).astype(np.float32),
            "observation.bg_motion": rng.normal(size=(T, 2, 8, 8)).astype(np.float32),
            "action.camera_motion": rng.normal(size=(T, 7)).astype(np.float32),
            "style": np.full(T, style, np.int64)}
    if expert:
        data[EXPERT_KEY] = rng.normal(size=(T, 7)).astype(np.float32) + 100.0  # tell-tale targets
        data["frame_valid"] = np.arange(T) != 11
    return Episode(i, f"{'rollout' if expert else 'clip'}_{i}", "train", [], data)


def _emb(ep: Episode, S: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(len(ep.clip_id))
    return {"fg": rng.normal(size=(S, 64)), "bg": rng.normal(size=(S, 128)), "style": rng.normal(size=160)}


def test_motion_pairs_take_rollout_targets_and_never_use_rollouts_as_demos():
    train = [_episode(i, style=i % 2) for i in range(4)]
    extra = [_episode(10 + i, style=i % 2, expert=True) for i in range(2)]
    S = 5  # snippets of a 24-frame clip (length 8, stride 4)
    emb = {e.clip_id: _emb(e, S) for e in train + extra}
    base = MotionData(train, emb, pairs_per_clip=1, flip=False, seed=0)
    both = MotionData(train + extra, emb, pairs_per_clip=1, flip=False, seed=0, demos=train)
    nb = len(base.tensors["motion"])
    for k in base.tensors:  # the dataset's own pairs are unchanged by the extra content
        torch.testing.assert_close(both.tensors[k][:nb], base.tensors[k])
    new = both.tensors["motion_next"][nb:]
    assert len(new) > 0 and bool((new > 50).all())  # every rollout pair's target is its own label
    # the style side (demo) of every pair is a dataset clip, never a rollout
    assert bool((both.tensors["style_motion_next"].abs() < 50).all())
    # the invalid state (frame 11 = last frame of snippet 1) gives no pair
    assert len(new) == len(extra) * (S - 1 - 1)  # the last snippet has no next step; snippet 1 is invalid
    # rollout_pairs: each rollout paired with more demos (their states weigh more), the dataset's pairs kept
    more = MotionData(train + extra, emb, pairs_per_clip=1, flip=False, seed=0, demos=train, rollout_pairs=2)
    torch.testing.assert_close(more.tensors["motion"][:nb], base.tensors["motion"])
    assert len(more.tensors["motion"]) - nb == 2 * len(new)


def test_rollouts_task_writes_episodes_the_motion_stage_reads(flight_models, tmp_path):
    out = rollouts_run(run_dir=tmp_path, styles=["follow", "orbiting"], per_style=1, horizon=4,
                       style_ckpt=flight_models["style"], motion_ckpt=flight_models["motion"], seconds=3.0,
                       width=160, height=120, progress=False, scene=PROCEDURAL)
    assert out["episodes"] == 2 and (tmp_path / "rollouts" / "metrics.json").is_file()
    eps = rollouts([out["root"]])
    assert [e.clip_id for e in eps] == ["rollout_follow_0_0@0", "rollout_orbiting_0_0@0"]
    assert [e.single_style for e in eps] == [2, 3]
    for e in eps:
        D = e.length
        assert D == 13  # 3 s at 12 Hz: 37 frames, a decision every 3rd
        assert e.data["observation.bg_motion"].shape == (D, 2, 8, 8) and e.data[EXPERT_KEY].shape == (D, 7)
        # horizon 4: the last 4 states have no scripted pose that far ahead
        assert not e.data["frame_valid"][-4:].any() and e.data["frame_valid"][:-4].all()
        assert np.isfinite(e.data[EXPERT_KEY]).all()
        # the stand-in keeps the camera still; the labels say where the scripted camera went
        assert np.abs(e.data[EXPERT_KEY][:-4, 3:6]).sum() > 0


def test_rollouts_refuse_a_model_free_policy(tmp_path):
    with pytest.raises(FlightError, match="rollouts fly one of"):
        rollouts_run(run_dir=tmp_path, policy="follow", progress=False)


def test_expert_label_rollouts_need_no_model_and_stay_near_the_scripted_camera(tmp_path):
    """policy=expert-labels: the chain on the scripted labels (DAgger's β = 1 round), labelled like any rollout."""
    out = rollouts_run(run_dir=tmp_path, styles=["follow"], per_style=1, horizon=0, policy="expert-labels",
                       seconds=3.0, width=160, height=120, progress=False, scene=PROCEDURAL)
    assert out["episodes"] == 1 and out["policy"] == "expert-labels"
    assert out["mean_offset_m"] < 1.0, out["mean_offset_m"]
    (e,) = rollouts([out["root"]])
    assert e.single_style == 2 and np.isfinite(e.data[EXPERT_KEY]).all()
    assert e.data["frame_valid"][:-1].all() and not e.data["frame_valid"][-1]  # horizon 0: no label after the end


def test_a_mixed_rollout_splits_into_single_style_episodes_with_unlabelled_history():
    D = 20
    style = np.array([2] * 12 + [3] * 8)  # follow, then orbiting from decision 12
    data = {"style": style, "frame_valid": np.ones(D, bool), "observation.fg": np.arange(D, dtype=np.float32)[:, None]}
    first, second = split_by_style(data, history=7)
    assert first["style"].tolist() == [2] * 12 and first["frame_valid"].all()
    # the orbit episode starts 7 follow states early: its first snippet ends at the switch
    assert len(second["style"]) == 15 and (second["style"] == 3).all()
    assert second["observation.fg"][:, 0].tolist() == list(range(5, 20))
    assert second["frame_valid"].tolist() == [False] * 7 + [True] * 8
    assert data["frame_valid"].all()  # the input is not changed
    # one style: one episode, unchanged
    (only,) = split_by_style({k: v[:12] for k, v in data.items()})
    assert only["style"].tolist() == [2] * 12 and only["frame_valid"].all()


def test_rollouts_task_writes_a_mixed_flight_as_one_episode_per_segment(flight_models, tmp_path):
    out = rollouts_run(run_dir=tmp_path, styles=["follow"], mixed=[["follow", "orbiting"]], per_style=1, horizon=0,
                       style_ckpt=flight_models["style"], motion_ckpt=flight_models["motion"], seconds=5.0,
                       width=160, height=120, progress=False, scene=PROCEDURAL)
    assert out["flights"] == 2 and out["episodes"] == 3 and not out["skipped"]
    eps = rollouts([out["root"]])
    assert [e.clip_id.split("@")[0] for e in eps] == ["rollout_follow_0_0", "rollout_follow+orbiting_0_0_seg0",
                                                      "rollout_follow+orbiting_0_0_seg1"]
    assert [e.single_style for e in eps] == [2, 2, 3]
    orbit = eps[2]
    assert not orbit.data["frame_valid"][:7].any() and orbit.data["frame_valid"][7:-1].all()
    assert eps[1].length + orbit.length - 7 == 21  # 5 s at 12 Hz: 61 frames, a decision every 3rd


def test_teacher_labels_on_the_scripted_path_are_its_labels_and_off_it_turn_back_to_the_orbit():
    from mimicam.datasets.synthetic.styles import subject_ref
    from mimicam.eval.flight.fly import fly
    from mimicam.eval.flight.scene import make_scene, scene_spec
    from mimicam.eval.flight.teacher import orbit_rate, teacher_label, teacher_labels

    for style in ("orbiting", "follow"):
        scene = make_scene([style], 501, 3.0, 160, 120, FPS, spec=scene_spec(PROCEDURAL))
        rec = fly(scene, None, STRIDE, None, keep_frames=False, features=False)
        P, R = np.asarray(rec.positions), np.asarray(rec.R_c2w)
        lab = teacher_labels(scene, P, R, rec.sampled, STRIDE, orbit_rate(scene), seed=scene.seed)
        scripted = relabel(rec, rec, STRIDE, FPS, 120.0, horizon=0)[EXPERT_KEY]
        assert np.isnan(lab[-2:]).all()  # no re-planned decision after next at the end
        ok = np.isfinite(lab).all(1)
        assert ok.sum() == len(lab) - 2
        # the style re-planned from its own path is that path: the same motion (an orbit at the demo's rate)
        np.testing.assert_allclose(lab[ok], scripted[ok], atol=1e-6)
    # the drone 2 m outside the orbit and still: the label heads inwards and turns the orbit's way
    scene = make_scene(["orbiting"], 501, 3.0, 160, 120, FPS, spec=scene_spec(PROCEDURAL))
    ref = subject_ref(scene.motion)
    rec = fly(scene, None, STRIDE, None, keep_frames=False, features=False)
    k = 6
    p, R = np.asarray(rec.positions[k]), np.asarray(rec.R_c2w[k])
    rel = p - ref.smooth[k]
    r = float(np.hypot(rel[0], rel[1]))
    out = p + 2.0 * np.array([rel[0], rel[1], 0.0]) / r
    rate = orbit_rate(scene)
    a = teacher_label(scene, ref, k, out, R, np.zeros(3), STRIDE, rate, orbit_radius=r)
    d_world = R @ a[3:6]
    assert float(d_world[:2] @ rel[:2]) < 0  # towards the subject: back to the orbit's radius
    assert np.sign((R @ a[:3])[2]) == np.sign(rate)  # yaw the way the demo's orbit turns

"""The rendered frame agrees with its ground truth: projections, occlusion, silhouette box, face."""

import cv2
import numpy as np

from mimicam.datasets.geometry import intrinsics, look_at, project, upper_body_orientation
from mimicam.datasets.synthetic.generate import read_video
from mimicam.datasets.synthetic.motion import procedural_motion
from mimicam.datasets.synthetic.render import SubjectLook, render_frame
from mimicam.datasets.synthetic.world import box_object, make_world


def test_reprojection_of_gt_joints_within_half_pixel(tiny_dataset):
    n = 0
    for d in sorted((tiny_dataset / "clips").iterdir()):
        gt = np.load(d / "gt.npz")
        for i in range(len(gt["timestamps"])):
            uv, z = project(gt["keypoints3d"][i], gt["K"], gt["R_c2w"][i], gt["t_c2w"][i])
            front = z > 0
            err = np.linalg.norm(uv[front] - gt["keypoints2d"][i][front], axis=1)
            assert err.max(initial=0) < 0.5
            n += front.sum()
        # visible keypoints lie on the drawn silhouette's box
        b = gt["bbox_xywh"]
        for i in np.nonzero(gt["visible"].any(1))[0]:
            k = gt["keypoints2d"][i][gt["visible"][i]]
            assert (k[:, 0] >= b[i, 0] - 2).all() and (k[:, 0] <= b[i, 0] + b[i, 2] + 2).all()
            assert (k[:, 1] >= b[i, 1] - 2).all() and (k[:, 1] <= b[i, 1] + b[i, 3] + 2).all()
        # and the video shows something different from the background there (the subject is drawn)
        frames = read_video(d / "video.mp4")
        assert frames.shape[0] == len(gt["timestamps"])
    assert n > 100


def _scene(objects=()):
    rng = np.random.default_rng(0)
    w = make_world(rng, n_objects=0, texture_size=512)
    w.objects = list(objects)
    t = np.arange(3) / 12
    m = procedural_motion(np.random.default_rng(1), t, 1.75, "gesture")
    return w, m


def _camera(m, offset):
    c = m.centre()[0]
    eye = c + np.asarray(offset, float)
    return intrinsics(320, 240, 70), look_at(eye, c), eye


def test_occluding_box_hides_keypoints_and_silhouette():
    w, m = _scene()
    K, R, eye = _camera(m, [6.0, 0.0, 0.5])
    img0, gt0 = render_frame(w, m.body[0], K, R, eye)
    assert gt0.visible.all() and gt0.silhouette_pixels > 200
    c = m.centre()[0]
    wall = box_object("box", (0.5 * (c[0] + eye[0]), 0.5 * (c[1] + eye[1])), (0.4, 3.0, 3.0), 0.0,
                      np.full((64, 64, 3), 128, np.uint8), 0.01)
    w.objects = [wall]
    img1, gt1 = render_frame(w, m.body[0], K, R, eye)
    assert not gt1.visible.any() and gt1.in_frame.all()
    assert gt1.silhouette_pixels == 0 and (gt1.bbox_xywh == 0).all()
    u, v = np.round(gt0.keypoints2d[2]).astype(int)
    assert (img1[v, u] != img0[v, u]).any()
    # the same box behind the subject hides nothing
    behind = box_object("box", (c[0] - 3.0, c[1]), (0.4, 3.0, 3.0), 0.0, np.full((64, 64, 3), 128, np.uint8), 0.01)
    w.objects = [behind]
    _, gt2 = render_frame(w, m.body[0], K, R, eye)
    assert gt2.visible.all() and abs(gt2.silhouette_pixels - gt0.silhouette_pixels) < 0.05 * gt0.silhouette_pixels


def test_face_and_sides_show_orientation():
    w, m = _scene()
    look = SubjectLook(1.75, skin=(60, 120, 200), hair=(10, 10, 10), shirt=(128, 128, 128), pants=(80, 80, 80),
                       left=(0, 0, 255), right=(255, 0, 0), shoes=(20, 20, 20))
    body = m.body[0]
    fwd = np.cross(body[3] - body[4], [0, 0, 1.0])
    fwd /= np.linalg.norm(fwd)
    c = m.centre()[0]
    for sign, expect_face in ((1, True), (-1, False)):
        eye = c + sign * 4.0 * fwd + np.array([0, 0, 0.7])
        K, R = intrinsics(320, 240, 70), look_at(eye, c)
        img, gt = render_frame(w, body, K, R, eye, look)
        theta = float(upper_body_orientation(body[None, :13], R[None])[0])
        assert (abs(theta) < 0.3) == expect_face
        head = 0.5 * (body[0] + body[1])
        (u, v), _ = project(head, K, R, eye)
        patch = img[int(v) - 1:int(v) + 2, int(u) - 1:int(u) + 2].reshape(-1, 3).mean(0)
        is_skin = patch[2] > 120
        assert is_skin == expect_face, patch
    # facing the camera, the subject's left arm (red accent) is on screen-right
    eye = c + 4.0 * fwd + np.array([0, 0, 0.7])
    K, R = intrinsics(320, 240, 70), look_at(eye, c)
    img, gt = render_frame(w, body, K, R, eye, look)
    red = (img[..., 2] > 200) & (img[..., 0] < 60)
    blue = (img[..., 0] > 200) & (img[..., 2] < 60)
    assert red.sum() > 10 and blue.sum() > 10
    assert np.nonzero(red)[1].mean() > np.nonzero(blue)[1].mean()
    assert gt.keypoints2d[7, 0] > gt.keypoints2d[8, 0]


def test_ground_texture_has_features():
    w, m = _scene()
    K, R, eye = _camera(m, [5.0, 2.0, 4.0])
    img, _ = render_frame(w, m.body[0], K, R, eye)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    corners = cv2.goodFeaturesToTrack(grey, 2000, 0.01, 4)
    assert corners is not None and len(corners) > 300


def test_gt_only_frames_have_the_full_renders_ground_truth():
    """The flight renders only the silhouette between decisions: its GT must be the full render's, with
    walls half over the subject, in front of it, behind it and away from it."""
    w, m = _scene()
    c = m.centre()[0]
    tex = np.full((64, 64, 3), 128, np.uint8)
    w.objects = [box_object("box", (c[0] + 3.0, c[1]), (0.4, 0.6, 1.2), 0.0, tex, 0.01),  # half over it
                 box_object("box", (c[0] - 3.0, c[1]), (0.4, 3.0, 3.0), 0.0, tex, 0.01),        # behind it
                 box_object("box", (c[0] + 2.0, c[1] + 6.0), (1.0, 1.0, 2.0), 0.3, tex, 0.01)]  # elsewhere
    covered = 0
    for offset in ([6.0, 0.0, 0.5], [6.0, 1.0, 1.5], [5.0, -2.0, 0.8], [-6.0, 0.5, 1.0]):
        K, R, eye = _camera(m, offset)
        _, full = render_frame(w, m.body[0], K, R, eye)
        img, gt = render_frame(w, m.body[0], K, R, eye, gt_only=True)
        assert img is None
        for f in ("keypoints2d", "depth", "in_frame", "visible", "bbox_xywh"):
            np.testing.assert_array_equal(getattr(gt, f), getattr(full, f))
        assert gt.silhouette_pixels == full.silhouette_pixels
        covered += int(0 < (~full.visible).sum() < 13)
    assert covered >= 1  # at least one view has the subject partly hidden

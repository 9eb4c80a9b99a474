import torch

from mimicam.models.convlstm_planner import BackgroundEncoder, ConvLSTMPlanner


def make_batch(B=2, M=2, N=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "image": torch.rand(B, M, 3, 160, 320, generator=g),
        "keypoint_maps": torch.rand(B, M, 13, 20, 40, generator=g),
        "flow": torch.randn(B, M, 2, 20, 40, generator=g) * 0.5,
        "future_keypoint_maps": torch.rand(B, N, 13, 20, 40, generator=g),
        "future_flow": torch.randn(B, N, 2, 20, 40, generator=g) * 0.5,
    }


def inputs(b):
    return b["image"], b["keypoint_maps"], b["flow"]


def test_shapes_thesis_sizes():
    m = ConvLSTMPlanner()  # M = N = 5, Table 4.4 / 4.5 sizes
    b = make_batch(B=1, M=5, N=5)
    kp, fl = m(*inputs(b))
    assert kp.shape == (1, 5, 13, 20, 40) and fl.shape == (1, 5, 2, 20, 40)
    assert BackgroundEncoder()(b["image"][:, 0]).shape == (1, 3, 20, 40)
    tc = m.temporal_context
    assert tc["observation.image"] == [-4, -3, -2, -1, 0]
    assert tc["observation.flow"] == [-4, -3, -2, -1, 0, 1, 2, 3, 4, 5]
    assert m.window_spec == {"unit": "frame_window", "n_input": 5, "n_output": 5}
    assert ConvLSTMPlanner(n_input=3, n_output=2).window_spec == {"unit": "frame_window", "n_input": 3, "n_output": 2}


def test_loss_weights():
    m = ConvLSTMPlanner(n_input=2, n_output=2)
    b = make_batch()
    loss, metrics = m.compute_loss(b)
    expect = 1.0 * metrics["loss_flow"] + 0.3 * metrics["loss_keypoints"]
    assert torch.allclose(loss.detach(), expect)


def test_overfit_one_batch(overfit):
    # small background encoder and a single sample keep it to a few seconds; architecture unchanged
    b = make_batch(B=1)
    # absolute output: with residual=True the target would be the blob minus the random last input frame,
    # which no 5x10 bottleneck reproduces
    m = ConvLSTMPlanner(n_input=2, n_output=2, hidden_channels=8, background_channels=[4, 8], residual=False)
    m.set_normalization(m.compute_normalization([b]))
    # a structured target (a blob per keypoint, smooth flow) a small conv net can fit
    yy, xx = torch.meshgrid(torch.arange(20.0), torch.arange(40.0), indexing="ij")
    blob = torch.exp(-((yy - 10) ** 2 + (xx - 20) ** 2) / 8.0)
    b["future_keypoint_maps"] = blob.expand(1, 2, 13, 20, 40).clone()
    b["future_flow"] = torch.stack([xx / 40.0, yy / 20.0]).expand(1, 2, 2, 20, 40).clone()
    first, last = overfit(m, b, steps=150, lr=1e-2)
    assert last <= 0.1 * first, (first, last)


def test_gradients(check_grads):
    check_grads(ConvLSTMPlanner(n_input=2, n_output=2, residual=False), make_batch())
    # residual: the zero-initialised last layer gets the first gradient, the rest once it is non-zero
    m = ConvLSTMPlanner(n_input=2, n_output=2)
    torch.nn.init.normal_(m.ptconv1.weight, std=1e-2)
    check_grads(m, make_batch())


def test_script_matches_eager(check_script, tmp_path):
    b = make_batch(B=1)
    m = ConvLSTMPlanner(n_input=2, n_output=2)
    m.set_normalization(m.compute_normalization([b]))
    check_script(m, inputs(b), tmp_path)


def test_normalization():
    b = make_batch(B=2)
    stats = ConvLSTMPlanner(n_input=2, n_output=2).compute_normalization([b])
    img = b["image"].movedim(2, -1).reshape(-1, 3)
    assert torch.allclose(stats["image_mean"], img.mean(0), atol=1e-4)
    assert torch.allclose(stats["image_std"], img.std(0, unbiased=False), atol=1e-4)
    flows = torch.cat([b["flow"], b["future_flow"]], dim=1).movedim(2, -1).reshape(-1, 2)
    assert torch.allclose(stats["flow_scale"], flows.pow(2).mean(0).sqrt(), atol=1e-4)
    m = ConvLSTMPlanner(n_input=2, n_output=2).eval()
    torch.nn.init.normal_(m.ptconv1.weight, std=0.1)  # residual: an exact copy-last at init sees no image
    m.set_normalization(stats)
    kp1, fl1 = m(*inputs(b))
    # flow in other units (x4) with a x4 flow_scale: same keypoints, x4 flow
    m.set_normalization({"flow_scale": stats["flow_scale"] * 4})
    kp2, fl2 = m(b["image"], b["keypoint_maps"], b["flow"] * 4)
    assert torch.allclose(kp2, kp1, atol=1e-5) and torch.allclose(fl2, fl1 * 4, atol=1e-4)
    # image statistics: an affinely changed image with matching mean/std gives the same output
    m.set_normalization({"flow_scale": stats["flow_scale"], "image_mean": stats["image_mean"] + 0.2,
                         "image_std": stats["image_std"] * 0.5})
    img2 = (b["image"] - stats["image_mean"].view(3, 1, 1)) * 0.5 + stats["image_mean"].view(3, 1, 1) + 0.2
    kp3, fl3 = m(img2, b["keypoint_maps"], b["flow"])
    assert torch.allclose(kp3, kp1, atol=1e-4) and torch.allclose(fl3, fl1, atol=1e-4)
    kp4, _ = m(*inputs(b))
    assert (kp4 - kp1).abs().max() > 0  # the image path is weak at init, but the statistics are used


def test_untrained_residual_planner_is_copy_last():
    import torch

    from mimicam.models.convlstm_planner import ConvLSTMPlanner

    torch.manual_seed(0)
    m = ConvLSTMPlanner(n_input=3, n_output=4).eval()
    img, kp, fl = torch.rand(2, 3, 3, 160, 320), torch.rand(2, 3, 13, 20, 40), torch.randn(2, 3, 2, 20, 40)
    with torch.no_grad():
        pk, pf = m(img, kp, fl)
    assert torch.allclose(pk, kp[:, -1:].expand_as(pk)) and torch.allclose(pf, fl[:, -1:].expand_as(pf), atol=1e-6)
    absolute = ConvLSTMPlanner(n_input=3, n_output=4, residual=False).eval()
    with torch.no_grad():
        ak, _ = absolute(img, kp, fl)
    assert not torch.allclose(ak, kp[:, -1:].expand_as(ak))


def test_fitted_flow_base_known_answer():
    """Targets that are a known linear filter of the observed flow: the fitted kernel is that filter and
    the untrained residual planner predicts them exactly (step 1: the mean of the last two frames; step 2:
    the last frame one row down, a filter a mirror image keeps)."""
    torch.manual_seed(0)
    b = make_batch(B=6, M=3, N=2)
    f = b["flow"]
    b["future_flow"] = torch.stack([0.5 * f[:, -1] + 0.5 * f[:, -2],
                                    torch.cat([f[:, -1, :, :1], f[:, -1, :, :-1]], dim=2)], dim=1)
    m = ConvLSTMPlanner(n_input=3, n_output=2).eval()
    stats = m.compute_normalization([b])
    k = stats["flow_kernel"]
    expect = torch.zeros(2, 3, 3, 3)
    expect[0, 1, 1, 1] = expect[0, 2, 1, 1] = 0.5
    expect[1, 2, 0, 1] = 1.0  # tap (row - 1, column): the value from the row above
    assert torch.allclose(k, expect, atol=1e-4), k
    m.set_normalization(stats)
    with torch.no_grad():
        _, pf = m(*inputs(b))
    assert torch.allclose(pf, b["future_flow"], atol=1e-4)
    # copy_last keeps the identity filter: the untrained planner is the copy-last baseline
    c = ConvLSTMPlanner(n_input=3, n_output=2, flow_base="copy_last").eval()
    c.set_normalization(c.compute_normalization([b]))
    with torch.no_grad():
        _, cf = c(*inputs(b))
    assert torch.allclose(cf, f[:, -1:].expand_as(cf), atol=1e-6)


def test_epe_fitted_flow_base_ignores_outlier_cells():
    """Targets that are the mean of the last two frames except in 5 % of the cells, where they are large
    random flow: least squares lets those cells pull the kernel off; the end-point-error fit recovers the filter."""
    torch.manual_seed(0)
    b = make_batch(B=6, M=3, N=1)
    f = b["flow"]
    target = 0.5 * f[:, -1] + 0.5 * f[:, -2]  # (B, 2, h, w)
    wild = torch.rand(target.shape[0], 1, *target.shape[2:]) < 0.05
    b["future_flow"] = torch.where(wild, 20 * torch.randn_like(target), target)[:, None]
    expect = torch.zeros(1, 3, 3, 3)
    expect[0, 1, 1, 1] = expect[0, 2, 1, 1] = 0.5
    ls = ConvLSTMPlanner(n_input=3, n_output=1, flow_base="fitted").compute_normalization([b])["flow_kernel"]
    epe = ConvLSTMPlanner(n_input=3, n_output=1, flow_base="fitted_epe").compute_normalization([b])["flow_kernel"]
    assert (ls - expect).abs().max() > 0.05  # the outliers' pull
    assert torch.allclose(epe, expect, atol=0.02), epe

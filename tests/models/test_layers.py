import torch

from mimicam.models.layers import ConvLSTMCell, Moments, masked_mean


def test_convlstm_cell_matches_lstm_equations():
    cell = ConvLSTMCell(2, 3, kernel_size=1)  # a 1x1 ConvLSTM is an LSTM per pixel
    x = torch.randn(4, 2, 5, 6)
    h, c = cell.init_state(x)
    assert h.shape == (4, 3, 5, 6) and (h == 0).all()
    h1, c1 = cell(x, (h, c))
    lstm = torch.nn.LSTMCell(2, 3)
    W = cell.gates.weight[:, :, 0, 0]  # (12, 5): [x | h] columns, gates i, f, o, g
    i, f, o, g = W.chunk(4)
    b = cell.gates.bias.chunk(4)
    with torch.no_grad():  # torch's LSTMCell gate order is i, f, g, o
        lstm.weight_ih.copy_(torch.cat([i[:, :2], f[:, :2], g[:, :2], o[:, :2]]))
        lstm.weight_hh.copy_(torch.cat([i[:, 2:], f[:, 2:], g[:, 2:], o[:, 2:]]))
        lstm.bias_ih.copy_(torch.cat([b[0], b[1], b[3], b[2]]))
        lstm.bias_hh.zero_()
    xp = x.permute(0, 2, 3, 1).reshape(-1, 2)
    hr, cr = lstm(xp)
    assert torch.allclose(h1.permute(0, 2, 3, 1).reshape(-1, 3), hr, atol=1e-6)
    assert torch.allclose(c1.permute(0, 2, 3, 1).reshape(-1, 3), cr, atol=1e-6)


def test_moments_and_masked_mean():
    m = Moments(2)
    a, b = torch.randn(10, 2), torch.randn(7, 2)
    m.update(a)
    m.update(torch.cat([b, torch.full((1, 2), float("nan"))]))  # NaN rows are skipped
    both = torch.cat([a, b])
    assert m.n == 17
    assert torch.allclose(m.mean(), both.mean(0), atol=1e-6)
    assert torch.allclose(m.std(), both.std(0, unbiased=False), atol=1e-5)
    assert torch.allclose(m.max_abs(), both.abs().amax(0))
    # channels along another dim (the planner's (..., 3, H, W) stacks): same as moving them last
    img = torch.rand(4, 2, 3, 5, 6) * 255
    c, ref = Moments(3), img.movedim(2, -1).reshape(-1, 3).double()
    c.update(img, dim=2)
    c.update(torch.cat([img[:1], torch.full((1, 2, 3, 5, 6), float("nan"))]), dim=-3)  # NaN: slow path
    ref = torch.cat([ref, img[:1].movedim(2, -1).reshape(-1, 3).double()])
    assert c.n == len(ref)
    assert torch.allclose(c.mean().double(), ref.mean(0), atol=1e-4)
    assert torch.allclose(c.std().double(), ref.std(0, unbiased=False), atol=1e-4)
    x = torch.tensor([[1.0, 2.0, 9.0]])
    assert masked_mean(x, torch.tensor([[True, True, False]])).item() == 1.5

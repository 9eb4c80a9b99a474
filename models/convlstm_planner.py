"""Seq2Seq ConvLSTM planner (thesis §4.3): future keypoint and flow maps from M observed frames.

Per frame the learned background encoder (Table 4.4: three 3x3 stride-2 convolutions, RGB 3x160x320 ->
3x20x40) is stacked with the 13 keypoint maps and the 2 flow maps into 18 channels (order: 13
keypoints, 3 background, 2 flow). The encoder (4 convolutions, Table 4.5) feeds one ConvLSTM cell
recurrently over the M inputs; the decoder runs the same cell (shared weights) for N steps and 4
transposed convolutions give 15 maps per step, split into 13 keypoint maps and 2 flow maps.

Choices where the thesis is silent or inconsistent:
- Table 4.5 lists strides (2, 1, 2, 1) for P-conv1..4 but output sizes 40x20, 20x10, 20x10, 10x5 from a
  40x20 input; the sizes only fit strides (1, 2, 1, 2), so we follow the sizes. The decoder uses
  strides (1, 2, 1, 2) as listed (10x5 -> 10x5 -> 20x10 -> 20x10 -> 40x20), but P-tconv1 gets a 2x2
  kernel instead of 1x1: a 1x1 stride-2 transposed convolution leaves 3 of 4 output pixels at the bias.
- ReLU after every (transposed) convolution except the last layer of each stack (background maps and
  the 15 output maps are linear).
- Decoder input: step 1 re-uses the encoding of the last observed frame; step k > 1 encodes the
  previous prediction (13 keypoint + 2 flow maps) stacked with the last observed background maps, with
  the same encoder convolutions (autoregressive, weights shared across steps).
- M = N = 5 by default (1.25 s at 4 fps): the thesis evaluates M and N but its numbers are not in the
  text we have.
- ``residual=True`` (default; a departure, issue #15): each predicted step is the last observed frame's
  keypoint and (normalised) flow maps plus the decoder's output, whose last layer starts at zero, so an
  untrained planner is exactly its flow base (below; with ``flow_base="copy_last"`` the copy-last-frame
  baseline) and training has to beat it; the thesis'
  absolute output is ``residual=False`` (measured: 0.94 EPE against copy-last's 0.47 in `make demo`).
- ``flow_base="fitted"`` (default; a departure, issue #15): the flow the residual starts from is not the
  last frame's but a linear filter of the M observed flow frames, one 3x3 kernel per (step, frame), the
  same for u and v, fitted by least squares on the training windows (and their mirror images) with the
  normalisation statistics and stored in the buffer ``flow_kernel`` (N, M, 3, 3). Observed flow is noisy
  from frame to frame, so a weighted average over time and neighbouring cells predicts the next frames
  better than the last frame alone (the fitted filter alone: 4-6 % lower EPE than copy-last at every step
  on the 8a15a1b demo's test windows; the trained planner on the 4 fps renders of b90641d: 1-3 %); the
  network then learns what is left. ``"copy_last"`` keeps the kernel at the copy-last filter.
- ``flow_base="fitted_epe"`` (the config's default; session 39): the same filter fitted to the error it is judged
  by, the end-point error (the length of each cell's (u, v) error, not its square), by iteratively reweighted
  least squares from the least-squares solution. Flow errors are heavy-tailed, so the squared fit shrinks
  every prediction towards zero (its taps sum to 0.79-0.94) where copy-last does not; on the windows of 110
  unseen clips the EPE fit alone is 6-7 % below copy-last at every step, the squared fit 3-5 % (README, session 39).
- Normalisation inside the module: buffers ``image_mean``/``image_std`` (3,) for RGB in [0, 1] and
  ``flow_scale`` (2,) (RMS of u and v over the training split; zero mean keeps the horizontal flip
  symmetric). Flow is divided by ``flow_scale`` on input and the predicted flow is multiplied back,
  so ``forward`` speaks cells per frame interval (docs/interface.md §3). The flow loss is computed in
  normalised units so α = 1, β = 0.3 balance comparable magnitudes.

Batch (§4): ``image`` (B, M, 3, 160, 320), ``keypoint_maps`` (B, M, 13, 20, 40), ``flow`` (B, M, 2, 20, 40),
targets ``future_keypoint_maps`` (B, N, 13, 20, 40), ``future_flow`` (B, N, 2, 20, 40).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mimicam.models.layers import ConvLSTMCell, Moments, set_buffers

N_KEYPOINTS, N_BACKGROUND, N_FLOW = 13, 3, 2
FLOW_BASES = ("fitted", "fitted_epe", "copy_last")
#: fitted_epe: reweighted least-squares passes (weights 1 / the cell's residual length, at least this share of
#: the flow RMS), windows kept for the fit (halved by stride when exceeded: the fit has 9 M N weights)
EPE_PASSES, EPE_FLOOR, EPE_MAX_WINDOWS = 4, 0.01, 1024


class BackgroundEncoder(nn.Module):
    """Table 4.4: RGB (B, 3, 160, 320) -> 3 background maps (B, 3, 20, 40)."""

    def __init__(self, channels: tuple[int, int] = (32, 64)):
        super().__init__()
        c1, c2 = channels
        self.conv1 = nn.Conv2d(3, c1, 3, stride=2, padding=1)  # 80x160
        self.conv2 = nn.Conv2d(c1, c2, 3, stride=2, padding=1)  # 40x80
        self.conv3 = nn.Conv2d(c2, N_BACKGROUND, 3, stride=2, padding=1)  # 20x40

    def forward(self, x: Tensor) -> Tensor:
        return self.conv3(F.relu(self.conv2(F.relu(self.conv1(x)))))


class ConvLSTMPlanner(nn.Module):
    """Seq2Seq ConvLSTM of Fig. 4.7 / Table 4.5; sizes and loss weights from the thesis."""

    __jit_unused_properties__ = ["temporal_context", "window_spec"]

    def __init__(self, n_input: int = 5, n_output: int = 5, hidden_channels: int = 4,
                 background_channels: Sequence[int] = (32, 64), alpha: float = 1.0, beta: float = 0.3,
                 residual: bool = True, flow_base: str = "fitted"):
        super().__init__()
        if flow_base not in FLOW_BASES:
            raise ValueError(f"flow_base must be one of {FLOW_BASES}, got {flow_base!r}")
        self.residual = bool(residual)
        self.flow_base = flow_base
        self.n_input = n_input
        self.n_output = n_output
        self.alpha = alpha
        self.n_keypoints, self.n_background, self.n_flow = N_KEYPOINTS, N_BACKGROUND, N_FLOW
        self.beta = beta
        self.background = BackgroundEncoder(tuple(background_channels))
        in_ch = N_KEYPOINTS + N_BACKGROUND + N_FLOW  # 18
        self.pconv1 = nn.Conv2d(in_ch, 8, 3, stride=1, padding=1)  # 8 x 20 x 40
        self.pconv2 = nn.Conv2d(8, 8, 3, stride=2, padding=1)  # 8 x 10 x 20
        self.pconv3 = nn.Conv2d(8, 8, 3, stride=1, padding=1)  # 8 x 10 x 20
        self.pconv4 = nn.Conv2d(8, 4, 1, stride=2)  # 4 x 5 x 10
        self.cell = ConvLSTMCell(4, hidden_channels, 3)  # shared by encoder and decoder
        self.ptconv4 = nn.ConvTranspose2d(hidden_channels, 4, 1, stride=1)  # 4 x 5 x 10
        self.ptconv3 = nn.ConvTranspose2d(4, 8, 3, stride=2, padding=1, output_padding=1)  # 8 x 10 x 20
        self.ptconv2 = nn.ConvTranspose2d(8, 8, 3, stride=1, padding=1)  # 8 x 10 x 20
        # 2x2 instead of the table's 1x1: a 1x1 stride-2 transposed conv only reaches 1 pixel in 4
        self.ptconv1 = nn.ConvTranspose2d(8, N_KEYPOINTS + N_FLOW, 2, stride=2)  # 15 x 20 x 40
        if self.residual:  # start as copy-last (see the module doc)
            nn.init.zeros_(self.ptconv1.weight)
            nn.init.zeros_(self.ptconv1.bias)
        self.register_buffer("image_mean", torch.zeros(3))
        self.register_buffer("image_std", torch.ones(3))
        self.register_buffer("flow_scale", torch.ones(N_FLOW))
        kernel = torch.zeros(n_output, n_input, 3, 3)
        kernel[:, -1, 1, 1] = 1.0  # copy-last until fitted
        self.register_buffer("flow_kernel", kernel)

    @property
    def temporal_context(self) -> dict[str, list[int]]:
        """Offsets <= 0 are the M inputs, offsets > 0 the N future targets."""
        past = list(range(-self.n_input + 1, 1))
        future = list(range(1, self.n_output + 1))
        return {"observation.image": past, "observation.keypoint_maps": past + future,
                "observation.flow": past + future}

    @property
    def window_spec(self) -> dict[str, int | str]:
        """What the windows read (`mimicam.datasets.windows.PlannerData.from_spec`): M inputs, N targets."""
        return {"unit": "frame_window", "n_input": self.n_input, "n_output": self.n_output}

    # -- normalisation ---------------------------------------------------------------------------
    @staticmethod
    def normalization_keys() -> list[str]:
        return ["image_mean", "image_std", "flow_scale", "flow_kernel"]

    def compute_normalization(self, batches: Iterable[dict[str, Tensor]]) -> dict[str, Tensor]:
        """Per-channel RGB mean/std and flow RMS (u, v) over the training batches, and with
        `flow_base="fitted"` (and `residual`) the least-squares flow kernel (N, M, 3, 3), with "fitted_epe" that
        kernel refitted to the end-point error on at most EPE_MAX_WINDOWS of the windows. A batch is
        either windows ("flow" (B, M, ...) with "future_flow" (B, N, ...)) or whole episodes ("flow"
        (B, T, ...), optional "frame_valid" (B, T)), whose windows are cut here."""
        img, flow = Moments(3), Moments(N_FLOW)
        fit = self.residual and self.flow_base in ("fitted", "fitted_epe")
        kept: list[tuple[Tensor, Tensor]] = []  # fitted_epe: the windows, for its reweighted passes
        stride = 1
        m, n = self.n_input, self.n_output
        xtx = torch.zeros(9 * m, 9 * m, dtype=torch.float64)
        xty = torch.zeros(9 * m, n, dtype=torch.float64)
        for b in batches:
            img.update(b["image"], dim=-3)  # (..., 3, H, W)
            flow.update(b["flow"], dim=-3)  # (..., 2, h, w)
            if "future_flow" in b:
                flow.update(b["future_flow"], dim=-3)
            if fit:
                for past, future in _flow_windows(b, m, n):
                    if self.flow_base == "fitted_epe":
                        kept.append((past[::stride], future[::stride]))
                        if sum(len(p) for p, _ in kept) > EPE_MAX_WINDOWS:
                            stride *= 2
                            kept = [(p[::2], f[::2]) for p, f in kept]
                    X = _taps(past).double()  # (cells, 9 M)
                    Y = future.permute(0, 2, 3, 4, 1).reshape(-1, n).double()  # (cells, N), rows as X's
                    xtx += X.T @ X
                    xty += X.T @ Y
        stats = {"image_mean": img.mean(), "image_std": img.std(), "flow_scale": flow.rms()}
        if fit and xtx.diagonal().sum() > 0:
            # and the mirror images: flipping every frame left-right (replicate padding is symmetric)
            # mirrors each 3x3 neighbourhood, i.e. permutes the columns of X (u's sign cancels in X^T X, X^T Y)
            mirror = torch.arange(9 * m).view(m, 3, 3).flip(-1).reshape(-1)
            xtx = xtx + xtx[mirror][:, mirror]
            xty = xty + xty[mirror]
            ridge = 1e-6 * xtx.diagonal().mean() * torch.eye(9 * m, dtype=torch.float64)
            w = torch.linalg.solve(xtx + ridge, xty)  # (9 M, N)
            if kept:
                w = _epe_fit(w, kept, float(stats["flow_scale"].mean()) * EPE_FLOOR)
            stats["flow_kernel"] = w.T.reshape(n, m, 3, 3).float()
        return stats

    def set_normalization(self, stats: dict[str, Tensor]) -> None:
        set_buffers(self, stats, self.normalization_keys())

    # -- network ---------------------------------------------------------------------------------
    def _encode(self, x: Tensor) -> Tensor:
        """(B, 18, 20, 40) -> (B, 4, 5, 10)."""
        x = F.relu(self.pconv1(x))
        x = F.relu(self.pconv2(x))
        x = F.relu(self.pconv3(x))
        return F.relu(self.pconv4(x))

    def _decode(self, h: Tensor) -> Tensor:
        """(B, hidden, 5, 10) -> (B, 15, 20, 40)."""
        y = F.relu(self.ptconv4(h))
        y = F.relu(self.ptconv3(y))
        y = F.relu(self.ptconv2(y))
        return self.ptconv1(y)

    def forward(self, image: Tensor, keypoint_maps: Tensor, flow: Tensor) -> tuple[Tensor, Tensor]:
        """image (B, M, 3, 160, 320), keypoint_maps (B, M, 13, 20, 40), flow (B, M, 2, 20, 40) ->
        future keypoint maps (B, N, 13, 20, 40), future flow (B, N, 2, 20, 40) in cells per interval."""
        return self.forward_maps(self.background_maps(image), keypoint_maps, flow)

    def background_maps(self, image: Tensor) -> Tensor:
        """RGB frames (..., 3, 160, 320) in [0, 1] -> the learned background maps (..., 3, 20, 40); per
        frame, so an evaluation can encode each frame once for all the windows it is in."""
        mean = self.image_mean.view(1, 3, 1, 1)
        std = self.image_std.view(1, 3, 1, 1)
        bg = self.background((image.reshape(-1, 3, image.shape[-2], image.shape[-1]) - mean) / std)
        lead: list[int] = list(image.shape[:-3])
        return bg.view(lead + [self.n_background, bg.shape[-2], bg.shape[-1]])

    def forward_maps(self, bg: Tensor, keypoint_maps: Tensor, flow: Tensor) -> tuple[Tensor, Tensor]:
        """`forward` from the frames' background maps (B, M, 3, 20, 40) (`background_maps`)."""
        B, M = bg.shape[0], bg.shape[1]
        fscale = self.flow_scale.view(1, 1, self.n_flow, 1, 1)
        maps = torch.cat([keypoint_maps, bg, flow / fscale], dim=2)  # (B, M, 18, 20, 40)
        z = self._encode(maps[:, 0])
        state = self.cell.init_state(z)
        for t in range(M):
            if t > 0:
                z = self._encode(maps[:, t])
            state = self.cell(z, state)
        # the residual's start (step k): the last keypoint maps and the flow base (copy-last or fitted filter)
        starts: list[Tensor] = []
        if self.residual:
            fn = maps[:, :, self.n_keypoints + self.n_background:]  # (B, M, 2, h, w), normalised
            h, w = fn.shape[-2], fn.shape[-1]
            stack = F.pad(fn.transpose(1, 2).reshape(B * self.n_flow, M, h, w), (1, 1, 1, 1), mode="replicate")
            base = F.conv2d(stack, self.flow_kernel).view(B, self.n_flow, self.n_output, h, w)
            starts = [torch.cat([maps[:, -1, :self.n_keypoints], base[:, :, k]], dim=1) for k in range(self.n_output)]
        outs: list[Tensor] = []
        for k in range(self.n_output):
            if k > 0:
                prev = outs[-1]  # (B, 15, 20, 40)
                z = self._encode(torch.cat([prev[:, :self.n_keypoints], bg[:, -1], prev[:, self.n_keypoints:]], dim=1))
            state = self.cell(z, state)
            out = self._decode(state[0])
            outs.append(starts[k] + out if self.residual else out)
        y = torch.stack(outs, dim=1)  # (B, N, 15, 20, 40)
        return y[:, :, :self.n_keypoints], y[:, :, self.n_keypoints:] * fscale

    # -- training / eval -------------------------------------------------------------------------
    def forward_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        return batch["image"], batch["keypoint_maps"], batch["flow"]

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """Eq. 4.9: α · MSE(flow, normalised) + β · MSE(keypoint maps)."""
        kp, fl = self(*self.forward_inputs(batch))
        fscale = self.flow_scale.view(1, 1, self.n_flow, 1, 1)
        loss_flow = F.mse_loss(fl / fscale, batch["future_flow"] / fscale)
        loss_kp = F.mse_loss(kp, batch["future_keypoint_maps"])
        loss = self.alpha * loss_flow + self.beta * loss_kp
        with torch.no_grad():
            epe = (fl - batch["future_flow"]).norm(dim=2).mean()  # cells per interval
        return loss, {"loss": loss.detach(), "loss_flow": loss_flow.detach(),
                      "loss_keypoints": loss_kp.detach(), "flow_epe": epe}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        kp, fl = self(*self.forward_inputs(batch))
        return {"future_keypoint_maps": kp, "future_flow": fl}


def _flow_windows(b: dict[str, Tensor], m: int, n: int):
    """(past (W, M, 2, h, w), future (W, N, 2, h, w)) of a normalisation batch: its windows, or those
    cut from its episodes where every frame is valid."""
    if "future_flow" in b:
        yield b["flow"][:, -m:].float(), b["future_flow"][:, :n].float()
        return
    fl = b["flow"].float()  # (B, T, 2, h, w)
    valid = b.get("frame_valid")
    for i in range(fl.shape[0]):
        T = fl.shape[1]
        starts = [t for t in range(T - m - n + 1) if valid is None or bool(valid[i, t:t + m + n].all())]
        if starts:
            idx = torch.tensor(starts)[:, None] + torch.arange(m + n)[None]
            win = fl[i][idx]  # (W, M + N, 2, h, w)
            yield win[:, :m], win[:, m:]


def _epe_fit(w: Tensor, kept: list[tuple[Tensor, Tensor]], floor: float) -> Tensor:
    """The flow kernel (9 M, N) minimising the mean end-point error over the kept windows (and their mirror
    images), by reweighted least squares from the least-squares `w`: each pass weighs every cell by 1 / its
    (u, v) residual's length (at least `floor`), per horizon step."""
    windows = [(p, f) for p, f in kept if len(p)]
    windows += [(_mirror(p), _mirror(f)) for p, f in windows]
    for _ in range(EPE_PASSES):
        xtx = torch.zeros(w.shape[1], w.shape[0], w.shape[0], dtype=torch.float64)
        xty = torch.zeros(w.shape[0], w.shape[1], dtype=torch.float64)
        for past, future in windows:
            X = _taps(past).double()  # (W 2 h w, 9 M)
            Y = future.permute(0, 2, 3, 4, 1).reshape(-1, w.shape[1]).double()  # (W 2 h w, N)
            W, _, C, h, wd = past.shape
            r = (X @ w - Y).view(W, C, h * wd, -1)
            wt = 1.0 / r.norm(dim=1, keepdim=True).clamp_min(floor).expand(-1, C, -1, -1).reshape(-1, w.shape[1])
            for k in range(w.shape[1]):
                xtx[k] += (X * wt[:, k:k + 1]).T @ X
            xty += X.T @ (wt * Y)
        ridge = 1e-6 * xtx.diagonal(dim1=1, dim2=2).mean() * torch.eye(w.shape[0], dtype=torch.float64)
        w = torch.stack([torch.linalg.solve(xtx[k] + ridge, xty[:, k]) for k in range(w.shape[1])], dim=1)
    return w


def _mirror(x: Tensor) -> Tensor:
    """Flow windows (W, T, 2, h, w) flipped left-right: columns reversed, u negated."""
    y = x.flip(-1).clone()
    y[:, :, 0] = -y[:, :, 0]
    return y


def _taps(x: Tensor) -> Tensor:
    """(W, M, 2, h, w) -> (W * 2 * h * w, 9 M): every cell's 3x3 neighbourhood (replicate padding) in each
    of the M frames, u and v as separate rows (the kernel is shared by them); the order of the kernel's
    (frame, row, column) flattening."""
    W, M, C, h, w = x.shape
    p = F.pad(x.transpose(1, 2).reshape(W * C, M, h, w), (1, 1, 1, 1), mode="replicate")
    cols = F.unfold(p, 3)  # (W C, M 9, h w)
    return cols.transpose(1, 2).reshape(-1, M * 9)

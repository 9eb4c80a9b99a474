"""Viewpoint predictor (thesis §4.2): next shot from the last K shots and the desired shot.

Encoder LSTM over the K = 5 past shot features s_<=t, decoder LSTM fed the desired shot s_d (one
step, initial state = the encoder's final state), Luong "general" attention score
``score(h_k, h_d) = h_d^T W h_k`` over the encoder states (Eq. 4.5-4.6), then the concatenation layer
``s_e = tanh(W_c [C_t; h_d])`` (Eq. 4.7) gives the next shot in normalised units.

Choices where the thesis is silent:
- Eq. 4.4 is a log-likelihood; we train with the MSE of the normalised next shot, i.e. the negative
  log-likelihood of a Gaussian with fixed unit variance (up to a constant).
- Normalisation (Eq. 4.3) lives inside the module: buffer ``shot_scale`` (5,) = (1, 1, max|x_s|,
  max|y_s|, max|z_s|) over the training split (the screen part of ``observation.shot`` is already
  divided by half the width / height). ``forward`` takes and returns raw shots (metres for T_s).
- One LSTM layer each for encoder and decoder.
- The tanh of Eq. 4.7 bounds the normalised output to (-1, 1): with the thesis' absolute output a
  subject outside the frame or a camera farther than the training maxima cannot be predicted; as a
  residual (below) it bounds the change per step instead.
- Departure (issue #15), `residual=True` (default): Eq. 4.7's output is the change from the last
  past shot, s_e = s_t + tanh(W_c [C_t; h_d]), with W_c near zero at the start, so an untrained predictor
  (almost) keeps the current shot (the honest baseline) and training learns the correction; the thesis'
  absolute output is `residual=False`.
- Departure (issue #15), `step_norm=True` (off in the class, on in configs/model/viewpoint_lstm.yaml): a shot
  changes by about 1 % of Eq. 4.3's range per frame, so in those units the next shot's change is a tiny
  target and a tiny input difference. Buffer ``step_scale`` (5,) = the RMS per-frame change of each axis over
  the training tuples; the encoder also reads each past shot's change from the one before (0 for the first;
  per ``step_scale``) and the decoder the desired shot's offset from the last past shot (Eq. 4.3's units,
  as it spans many frames); the residual is
  s_t + STEP_RANGE · step_scale · tanh(W_c [C_t; h_d]) and the loss is its MSE in ``step_scale`` units.

Batch (docs/interface.md §4): ``shot_past`` (B, K, 5), ``shot_desired`` (B, 5), ``shot_next`` (B, 5).
Windows: ``temporal_context`` gives ``observation.shot`` at offsets -K+1..0 (shot_past) and +1
(shot_next); ``shot_desired`` is ``observation.shot`` at a variable offset d >= ``desired_offset_min``
(the thesis' sliding windows of length L >= 20 frames: first K frames = past, frame K+1 = next, last
frame = desired, so d = L - K), drawn by the windows code up to the episode end. ``window_spec``
({"unit": "shot_tuple", "history": K, "min_window": 20}) is what the windows read.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mimicam.models.layers import Moments, set_buffers

SHOT_DIM = 5
#: with step_norm, the largest change per frame the residual can give, in step_scale units (RMS changes)
STEP_RANGE = 4.0


class ViewpointLSTM(nn.Module):
    """Seq2seq LSTM with Luong general attention predicting the next 5-dim shot (thesis Fig. 4.3)."""

    __jit_unused_properties__ = ["temporal_context", "desired_offset_min", "window_spec"]

    def __init__(self, hidden_size: int = 512, history: int = 5, num_layers: int = 1,
                 min_window: int = 20, residual: bool = True, step_norm: bool = False, loss: str = "mse"):
        super().__init__()
        if loss not in ("mse", "norm"):
            raise ValueError(f"ViewpointLSTM: loss must be mse or norm, got {loss!r}")
        self.loss = loss
        if step_norm and not residual:
            raise ValueError("ViewpointLSTM: step_norm=True needs residual=True (it scales the change of the shot)")
        self.hidden_size = hidden_size
        self.residual = bool(residual)
        self.step_norm = bool(step_norm)
        self.step_range = STEP_RANGE  # an attribute: TorchScript does not read module globals
        self.history = history
        self.min_window = min_window
        n_in = 2 * SHOT_DIM if self.step_norm else SHOT_DIM  # with step_norm: the shot and its change
        self.encoder = nn.LSTM(n_in, hidden_size, num_layers, batch_first=True)
        self.decoder = nn.LSTM(n_in, hidden_size, num_layers, batch_first=True)
        self.score = nn.Linear(hidden_size, hidden_size, bias=False)  # W of h_d^T W h_k
        self.concat = nn.Linear(2 * hidden_size, SHOT_DIM)  # W_c of Eq. 4.7
        if self.residual:  # start (almost) as "keep the current shot"; not exactly 0, so gradients flow
            nn.init.normal_(self.concat.weight, std=1e-2)
            nn.init.zeros_(self.concat.bias)
        self.register_buffer("shot_scale", torch.ones(SHOT_DIM))
        # always a buffer (TorchScript sees one attribute); saved only with step_norm, so older checkpoints load
        self.register_buffer("step_scale", torch.ones(SHOT_DIM), persistent=self.step_norm)

    # -- windows ---------------------------------------------------------------------------------
    @property
    def temporal_context(self) -> dict[str, list[int]]:
        """``observation.shot`` offsets: the first K are ``shot_past``, the last (+1) is ``shot_next``."""
        return {"observation.shot": list(range(-self.history + 1, 2))}

    @property
    def desired_offset_min(self) -> int:
        """Smallest offset of ``shot_desired`` (window length ``min_window`` minus K)."""
        return self.min_window - self.history

    @property
    def window_spec(self) -> dict[str, int | str]:
        """What the windows read (`mimicam.datasets.windows.ViewpointData.from_spec`): K past shots and the
        shortest sliding window, in frames."""
        return {"unit": "shot_tuple", "history": self.history, "min_window": self.min_window}

    # -- normalisation ---------------------------------------------------------------------------
    @staticmethod
    def normalization_keys() -> list[str]:
        return ["shot_scale", "step_scale"]

    @staticmethod
    def compute_normalization(batches: Iterable[dict[str, Tensor]]) -> dict[str, Tensor]:
        """Eq. 4.3: per-axis max |T_s| over every shot of the training batches (screen part stays 1), and
        the RMS per-frame change of each axis (consecutive past shots, and the next shot from the last)."""
        m, step = Moments(SHOT_DIM), Moments(SHOT_DIM)
        for b in batches:
            for k in ("shot_past", "shot_desired", "shot_next"):
                if k in b:
                    m.update(b[k])
            if "shot_past" in b:
                past = b["shot_past"]
                step.update(past[:, 1:] - past[:, :-1])
                if "shot_next" in b:
                    step.update(b["shot_next"] - past[:, -1])
        scale = m.max_abs()
        scale[:2] = 1.0
        return {"shot_scale": scale, "step_scale": step.rms(eps=1e-6)}

    def set_normalization(self, stats: dict[str, Tensor]) -> None:
        if not self.step_norm:  # the thesis' normalisation: the per-frame change is not used
            stats = {k: v for k, v in stats.items() if k != "step_scale"}
        set_buffers(self, stats, self.normalization_keys())

    # -- network ---------------------------------------------------------------------------------
    @torch.jit.export
    def attend(self, shot_past: Tensor, shot_desired: Tensor) -> tuple[Tensor, Tensor]:
        """Next shot (B, 5) in raw units and the attention weights a_k (B, K) over the past shots."""
        x = shot_past / self.shot_scale  # (B, K, 5)
        d = (shot_desired / self.shot_scale).unsqueeze(1)  # (B, 1, 5)
        if self.step_norm:
            change = torch.diff(shot_past, dim=1, prepend=shot_past[:, :1]) / self.step_scale  # (B, K, 5)
            offset = ((shot_desired - shot_past[:, -1]) / self.shot_scale).unsqueeze(1)  # (B, 1, 5)
            x_in, d = torch.cat([x, change], dim=2), torch.cat([d, offset], dim=2)
        else:
            x_in = x
        enc, state = self.encoder(x_in)  # (B, K, H)
        dec, _ = self.decoder(d, state)  # (B, 1, H)
        h_d = dec[:, 0]  # (B, H)
        scores = torch.bmm(self.score(enc), h_d.unsqueeze(2)).squeeze(2)  # (B, K) = h_d^T W h_k
        a = torch.softmax(scores, dim=1)  # (B, K)
        context = torch.bmm(a.unsqueeze(1), enc).squeeze(1)  # (B, H), Eq. 4.5
        s_e = torch.tanh(self.concat(torch.cat([context, h_d], dim=1)))  # (B, 5), Eq. 4.7
        if self.step_norm:
            return shot_past[:, -1] + self.step_range * self.step_scale * s_e, a
        if self.residual:
            s_e = s_e + x[:, -1]
        return s_e * self.shot_scale, a

    def forward(self, shot_past: Tensor, shot_desired: Tensor) -> Tensor:
        """shot_past (B, K, 5), shot_desired (B, 5) -> next shot (B, 5), raw units."""
        return self.attend(shot_past, shot_desired)[0]

    # -- training / eval -------------------------------------------------------------------------
    def forward_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        return batch["shot_past"], batch["shot_desired"]

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """MSE of the normalised next shot (with step_norm: per RMS per-frame change), or with loss="norm"
        the mean length of its screen error plus that of its T_s error in those units; metrics: screen
        error (normalised) and T_s error (metres)."""
        pred = self(*self.forward_inputs(batch))  # (B, 5)
        target = batch["shot_next"]
        unit = self.step_scale if self.step_norm else self.shot_scale
        if self.loss == "norm":  # the errors as they are scored: the length of the screen and position errors
            e = (pred - target) / unit
            loss = ((e[:, :2].square().sum(1) + 1e-6).sqrt() + (e[:, 2:].square().sum(1) + 1e-6).sqrt()).mean()
        else:
            loss = F.mse_loss(pred / unit, target / unit)
        with torch.no_grad():
            err = pred - target
            metrics = {
                "loss": loss.detach(),
                "err_screen": err[:, :2].norm(dim=1).mean(),
                "err_position_m": err[:, 2:].norm(dim=1).mean(),
            }
        return loss, metrics

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        shot, att = self.attend(*self.forward_inputs(batch))
        return {"shot_next": shot, "attention": att}

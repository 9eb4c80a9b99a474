"""Building blocks shared by the Mimicam models (thesis chapter 4).

Also the small normalisation protocol every model follows (see docs/interface.md §4):

- ``Model.normalization_keys()`` names the buffers that hold training-split statistics;
- ``Model.compute_normalization(batches)`` (static, except where the statistics depend on the model's
  sizes: the planner's flow kernel) reduces an iterable of training batches (dicts of the §4 keys) to
  ``{buffer name: tensor}``;
- ``model.set_normalization(stats)`` copies them into the buffers (saved in the state dict).

The training loop only needs ``model.set_normalization(model.compute_normalization(batches))``.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor, nn


class NormalizationError(ValueError):
    """Statistics that do not fit a model's normalisation buffers (unknown key, wrong shape, NaN)."""


def set_buffers(module: nn.Module, stats: dict[str, Tensor], keys: Iterable[str]) -> None:
    """Copy `stats[k]` into buffer `k` of `module` for each key present; unknown keys are an error."""
    keys = list(keys)
    unknown = sorted(set(stats) - set(keys))
    if unknown:
        raise NormalizationError(f"{type(module).__name__}: unknown normalisation keys {unknown}; "
                                 f"expected a subset of {keys}")
    buffers = dict(module.named_buffers())
    for k, v in stats.items():
        v = torch.as_tensor(v, dtype=torch.float32)
        buf = buffers[k]
        if v.shape != buf.shape:
            raise NormalizationError(f"{type(module).__name__}: statistic '{k}' has shape {tuple(v.shape)}, "
                                     f"buffer expects {tuple(buf.shape)}")
        if not torch.isfinite(v).all():
            raise NormalizationError(f"{type(module).__name__}: statistic '{k}' is not finite: {v}")
        buf.copy_(v.to(buf.device))


def _chunked_sq(x: Tensor, dim: int, chunk: int = 1 << 22) -> Tensor:
    """Per-channel (along `dim`) sum of squares in float64, a few million elements at a time."""
    x = x.movedim(dim, -1)  # a view; channels last, chunks along dim 0
    other = list(range(x.dim() - 1))
    if x.dim() == 1:
        return x.double().square()
    step = max(1, chunk // max(x[0].numel(), 1))
    return sum(x[i:i + step].double().square_().sum(other) for i in range(0, x.shape[0], step))


class Moments:
    """Running per-channel count, sum, sum of squares and max |x| over the last axis of many tensors."""

    def __init__(self, dim: int):
        self.n = 0
        self.sum = torch.zeros(dim, dtype=torch.float64)
        self.sq = torch.zeros(dim, dtype=torch.float64)
        self.absmax = torch.zeros(dim, dtype=torch.float64)

    def update(self, x: Tensor, dim: int = -1) -> None:
        """Add the rows of `x` whose channels lie along `dim` (default last); NaN rows are skipped."""
        x = x.detach()
        dim = dim % x.dim()
        if not bool(torch.isfinite(x).all()):  # only then copy into rows, to drop the NaN ones
            x = x.movedim(dim, -1).reshape(-1, self.sum.numel())
            x, dim = x[torch.isfinite(x).all(dim=1)], 1
            if x.numel() == 0:
                return
        other = [d for d in range(x.dim()) if d != dim]  # summed in place: no copy of an image stack
        self.n += x.numel() // max(x.shape[dim], 1)
        self.sum += x.sum(other, dtype=torch.float64)
        self.sq += _chunked_sq(x, dim)
        self.absmax = torch.maximum(self.absmax, x.abs().amax(other).double())

    def mean(self) -> Tensor:
        return (self.sum / max(self.n, 1)).float()

    def std(self, eps: float = 1e-4) -> Tensor:
        """Population std, floored at `eps` so a constant channel does not blow the input up."""
        m = self.sum / max(self.n, 1)
        var = (self.sq / max(self.n, 1) - m * m).clamp(min=0.0)
        return var.sqrt().clamp(min=eps).float()

    def rms(self, eps: float = 1e-4) -> Tensor:
        """Root mean square (a zero-mean scale, keeps a sign flip symmetric)."""
        return (self.sq / max(self.n, 1)).sqrt().clamp(min=eps).float()

    def max_abs(self, eps: float = 1e-6) -> Tensor:
        return self.absmax.clamp(min=eps).float()


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of `x` over entries where `mask` (broadcastable to x) is true; 0 when the mask is empty."""
    m = mask.to(x.dtype).expand_as(x)
    return (x * m).sum() / m.sum().clamp(min=1.0)


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM cell (Shi et al. 2015, thesis ref. [78]) without peephole connections.

    One convolution of kernel `kernel_size` over [x; h] gives the four gates (i, f, o, g).
    x (B, C_in, H, W), state (h, c) each (B, C_hidden, H, W) -> (h', c').
    """

    def __init__(self, in_channels: int, hidden_channels: int, kernel_size: int = 3):
        super().__init__()
        self.hidden_channels = hidden_channels
        self.gates = nn.Conv2d(in_channels + hidden_channels, 4 * hidden_channels, kernel_size,
                               padding=kernel_size // 2)

    def init_state(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Zero (h, c) matching the batch and spatial size of x (B, C_in, H, W)."""
        z = torch.zeros(x.shape[0], self.hidden_channels, x.shape[2], x.shape[3], dtype=x.dtype, device=x.device)
        return z, z.clone()

    def forward(self, x: Tensor, state: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        h, c = state
        i, f, o, g = torch.chunk(self.gates(torch.cat([x, h], dim=1)), 4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c

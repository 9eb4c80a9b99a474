"""Camera-motion predictor f_θ for one-shot imitation filming (thesis §4.4, Eq. 4.15).

Context network: FC 128 -> FC 64 on [style feature v (160); fg_embed (64); bg_embed (128)] of the
latest 8-frame snippet -> context embedding C_t (64). Action network: FC 32 -> FC 7 on [C_t; current
camera motion a_t (7)] -> next motion a_{t+1} = (ω (3, rad/s), unit direction (3), scale s (1)).
The inputs are embeddings of a FROZEN style extractor (trained separately, as in the thesis).

Loss (``loss="proposed"``, Eq. 4.15): content term + λ · style term, λ = 0.7. Following the thesis'
prose ("the context embedding, calculated from the style feature of the style video and the content
snippet, should predict the next action for the content snippet and style snippet respectively"), the
style term re-uses the content context C_t with the DTW-matched style snippet's current motion and
target (``style_context="content"``); ``style_context="style"`` instead builds the context from the
style snippet's own embeddings (the literal o^s of Eq. 4.15).
Baseline ``loss="duan"`` (Duan et al. [67] as the thesis compares it): the same network and inputs
trained only by the action-prediction error of the content video conditioned on the demo's style
feature, i.e. the content term alone (no DTW-matched style term). The extractor stays frozen in both
(the thesis reports end-to-end training of the extractor does not work: vanishing gradients).

Per-term error (choice; Eq. 4.15 writes a plain norm): mean squared ω error in units of the
training std + ``dir_weight`` · (1 - cos) between predicted and true directions (angle-aware) + squared
scale error in units of its std. Metrics in physical units: ``err_omega`` mean ‖ω̂ - ω‖ (rad/s),
``err_dir`` mean angle between directions (rad), ``err_scale`` mean |ŝ - s|.

Choices: ReLU after every hidden layer (and on C_t); residual output (``residual=True``): the network
predicts the CHANGE of the motion, in units of the training std of one-step changes (``delta_std``),
from a near-zero initialised last layer, so an untrained predictor is the constant-motion baseline and every
learned correction has to pay for itself; the direction is normalise(current direction + correction)
and always unit length. ``motion_history=2`` (default) also gives the action network the last change
a_t - a_{t-1} (in ``delta_std`` units): the thesis feeds "the current camera motion" only
(``motion_history=1``), but at 4 fps one motion sample carries no trend, and measured on held-out
synthetic clips the trend is what lets a learned predictor beat constant motion at all (README).
``context_dropout`` (default 0.5) drops units of C_t while training: with a few dozen training clips
the context otherwise memorises per-clip scale changes. ``history_noise`` / ``history_dropout``
(default 0, training only; issue #17) perturb the content's motion history so that it gives the answer
away less: measured in closed loop on the demo's data they were not separable from 0 (README).
``demo_motion`` (issue #17, an addition; on in configs/model/motion_predictor.yaml, off in the constructor
and the thesis-literal config): the action network also reads the gap a^s_t - a_t between the DTW-matched
style snippet's current motion and the content's (in motion_std units): the demo's trajectory, not only
its style feature; onboard a^s_t is the demo's motion label at the same progress. A
one-step loss with the true history gives it a small weight (0.002-0.07 of the gap per step on validation
pairs), which adds up over a flight: an orbit's turn rate is pulled towards the demo's (README, session 34).
Normalisation buffers ``motion_mean`` / ``motion_std`` / ``delta_std`` (7,) from the training split.

Batch (§4): ``style_feature`` (B, 160), ``fg_embed`` (B, 64), ``bg_embed`` (B, 128), ``motion_prev``,
``motion``, ``motion_next`` (B, 7) = a_{t-1}, a_t, a_{t+1}; the DTW-matched style snippet:
``style_fg_embed``, ``style_bg_embed``, ``style_motion_prev``, ``style_motion``, ``style_motion_next``
(``style_feature`` v is shared by both terms).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mimicam.models.layers import Moments, set_buffers
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE

MOTION_DIM = 7
LOSSES = ("proposed", "duan")
#: units of the loss: the motions' training std (the thesis) or their one-step changes' ("delta"; README, session 36)
LOSS_UNITS = ("motion", "delta")


def _context_offsets() -> dict[str, list[int]]:
    snippet = list(range(-SNIPPET_LENGTH + 1, 1))  # the latest snippet (8 frames), sample frame last
    return {"observation.fg": snippet, "observation.bg_motion": snippet, "action.camera_motion": [-1, 0, 1]}


def motion_loss_terms(pred: Tensor, target: Tensor, std: Tensor, dir_weight: float | Tensor = 1.0
                      ) -> tuple[Tensor, Tensor]:
    """Per-pair error of predicted vs true motions (B, 7) in the loss' units (B,): the mean squared ω error
    per training std + dir_weight · (1 - cos) of the directions + the squared scale error per std; and the cos."""
    d_omega = (pred[:, :3] - target[:, :3]) / std[:3]  # (B, 3)
    d_scale = (pred[:, 6] - target[:, 6]) / std[6]  # (B,)
    p_dir, t_dir = pred[:, 3:6], target[:, 3:6]
    cos = (p_dir * t_dir).sum(1) / (p_dir.norm(dim=1) * t_dir.norm(dim=1)).clamp(min=1e-6)  # (B,)
    return d_omega.pow(2).mean(1) + dir_weight * (1.0 - cos) + d_scale.pow(2), cos


def motion_errors(pred: Tensor, target: Tensor, std: Tensor, dir_weight: float | Tensor = 1.0
                  ) -> tuple[Tensor, dict[str, Tensor]]:
    """Angle-aware error of predicted vs true motions (B, 7); returns (loss, metrics in physical units)."""
    terms, cos = motion_loss_terms(pred, target, std, dir_weight)
    loss = terms.mean()
    with torch.no_grad():
        metrics = {
            "err_omega": (pred[:, :3] - target[:, :3]).norm(dim=1).mean(),
            "err_dir": torch.acos(cos.clamp(-1.0, 1.0)).mean(),
            "err_scale": (pred[:, 6] - target[:, 6]).abs().mean(),
        }
    return loss, metrics


class MotionPredictor(nn.Module):
    """f_θ(a_t, v, o_t) -> a_{t+1}: context network (128, 64) + action network (32, 7)."""

    __constants__ = ["residual", "motion_history", "demo_motion"]
    temporal_context = _context_offsets()
    #: windows: a content episode and a style episode of the same style, cut into the style extractor's
    #: snippets; each content snippet takes the style snippet it meets first on the DTW path
    window_spec = {"unit": "pair", "snippet_length": SNIPPET_LENGTH, "snippet_stride": SNIPPET_STRIDE,
                   "match": "mimicam.models.matching.matched_index of match_videos on [fg_embed; bg_embed]"}

    def __init__(self, style_dim: int = 160, fg_dim: int = 64, bg_dim: int = 128,
                 context_sizes: Sequence[int] = (128, 64), action_hidden: int = 32, loss: str = "proposed",
                 style_weight: float = 0.7, style_context: str = "content", dir_weight: float = 1.0,
                 residual: bool = True, motion_history: int = 2, context_dropout: float = 0.5,
                 history_noise: float = 0.0, history_dropout: float = 0.0, demo_motion: bool = False,
                 unroll: int = 1, loss_units: str = "motion"):
        super().__init__()
        if loss_units not in LOSS_UNITS:
            raise ValueError(f"MotionPredictor: loss_units must be one of {LOSS_UNITS}, got {loss_units!r}")
        self.loss_units = loss_units
        if int(unroll) < 1:
            raise ValueError(f"MotionPredictor: unroll must be >= 1 (decisions per training sample), got {unroll!r}")
        self.unroll = int(unroll)
        if self.unroll > 1:  # the dataset resolves the unrolled decisions (MotionData's `unroll_*` columns)
            self.window_spec = dict(MotionPredictor.window_spec, unroll=self.unroll)
        if motion_history not in (1, 2):
            raise ValueError(f"MotionPredictor: motion_history must be 1 (a_t) or 2 (a_t and a_t - a_t-1), "
                             f"got {motion_history!r}")
        if loss not in LOSSES:
            raise ValueError(f"MotionPredictor: loss must be one of {LOSSES}, got {loss!r}")
        if style_context not in ("content", "style"):
            raise ValueError(f"MotionPredictor: style_context must be 'content' or 'style', got {style_context!r}")
        self.loss_kind, self.style_weight, self.style_context = loss, style_weight, style_context
        self.dir_weight, self.residual, self.motion_history = dir_weight, residual, int(motion_history)
        self.history_noise, self.history_dropout = float(history_noise), float(history_dropout)
        self.demo_motion = bool(demo_motion)
        layers: list[nn.Module] = []
        width = style_dim + fg_dim + bg_dim
        for size in context_sizes:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.context_net = nn.Sequential(*layers)
        self.context_dropout = nn.Dropout(float(context_dropout))
        n_motion = MOTION_DIM * (self.motion_history + int(self.demo_motion))
        self.action_net = nn.Sequential(nn.Linear(width + n_motion, action_hidden), nn.ReLU(),
                                        nn.Linear(action_hidden, MOTION_DIM))
        if residual:  # start (almost) as the constant-motion baseline; not exactly 0, so gradients flow
            nn.init.normal_(self.action_net[-1].weight, std=1e-2)
            nn.init.zeros_(self.action_net[-1].bias)
        self.register_buffer("motion_mean", torch.zeros(MOTION_DIM))
        self.register_buffer("motion_std", torch.ones(MOTION_DIM))
        self.register_buffer("delta_std", torch.ones(MOTION_DIM))

    # -- normalisation ---------------------------------------------------------------------------
    @staticmethod
    def normalization_keys() -> list[str]:
        return ["motion_mean", "motion_std", "delta_std"]

    @staticmethod
    def compute_normalization(batches: Iterable[dict[str, Tensor]]) -> dict[str, Tensor]:
        """Mean / std of the current motion and std of its one-step change a_{t+1} - a_t over the
        training batches (content and style snippets)."""
        m, d = Moments(MOTION_DIM), Moments(MOTION_DIM)
        for b in batches:
            for pre in ("", "style_"):
                if pre + "motion" in b:
                    m.update(b[pre + "motion"])
                    if pre + "motion_next" in b:
                        d.update(b[pre + "motion_next"] - b[pre + "motion"])
        # floor 1e-3: e.g. a clip set that never rolls has a ~0 std of ω_z
        return {"motion_mean": m.mean(), "motion_std": m.std(eps=1e-3), "delta_std": d.std(eps=1e-3)}

    def set_normalization(self, stats: dict[str, Tensor]) -> None:
        set_buffers(self, stats, self.normalization_keys())

    # -- network ---------------------------------------------------------------------------------
    @torch.jit.export
    def context(self, style_feature: Tensor, fg_embed: Tensor, bg_embed: Tensor) -> Tensor:
        """Context embedding C_t (B, 64) from v (B, 160), fg (B, 64), bg (B, 128)."""
        return self.context_net(torch.cat([style_feature, fg_embed, bg_embed], dim=1))

    @torch.jit.export
    def act(self, context: Tensor, motion: Tensor, motion_prev: Tensor,
            demo_motion: Optional[Tensor] = None) -> Tensor:
        """Next motion (B, 7) from C_t (B, 64), the current motion a_t (B, 7), the previous one
        a_{t-1} (B, 7; unused when motion_history=1) and, with ``demo_motion``, the demo's motion a^s_t
        (B, 7) where it matches the content (None: no gap to it)."""
        parts = [self.context_dropout(context), (motion - self.motion_mean) / self.motion_std]
        if self.motion_history == 2:
            parts.append((motion - motion_prev) / self.delta_std)
        if self.demo_motion:
            gap = torch.zeros_like(motion) if demo_motion is None else demo_motion - motion
            parts.append(gap / self.motion_std)
        raw = self.action_net(torch.cat(parts, dim=1))  # (B, 7)
        if self.residual:
            omega = motion[:, :3] + raw[:, :3] * self.delta_std[:3]
            direction = motion[:, 3:6] + raw[:, 3:6] * self.delta_std[3:6]
            scale = motion[:, 6:] + raw[:, 6:] * self.delta_std[6:]
        else:
            omega = self.motion_mean[:3] + raw[:, :3] * self.motion_std[:3]
            direction = raw[:, 3:6]
            scale = self.motion_mean[6:] + raw[:, 6:] * self.motion_std[6:]
        return torch.cat([omega, F.normalize(direction, dim=1, eps=1e-6), scale], dim=1)

    def forward(self, style_feature: Tensor, fg_embed: Tensor, bg_embed: Tensor, motion: Tensor,
                motion_prev: Tensor, demo_motion: Optional[Tensor] = None) -> Tensor:
        """v (B, 160), fg_embed (B, 64), bg_embed (B, 128), motion a_t (B, 7), motion_prev a_{t-1} (B, 7),
        demo_motion a^s_t (B, 7, optional: read only with ``demo_motion=True``) -> next motion a_{t+1} (B, 7)."""
        return self.act(self.context(style_feature, fg_embed, bg_embed), motion, motion_prev, demo_motion)

    # -- training / eval -------------------------------------------------------------------------
    def forward_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, ...]:
        ins = (batch["style_feature"], batch["fg_embed"], batch["bg_embed"], batch["motion"], batch["motion_prev"])
        return ins + (batch["style_motion"],) if self.demo_motion else ins

    def perturb_history(self, motion: Tensor, motion_prev: Tensor) -> tuple[Tensor, Tensor]:
        """Training only: the content's motion history made less of a give-away. ``history_noise`` (in
        motion_std units) shifts a_t and a_{t-1} together (the trend stays, the level is off, as after a
        closed-loop error); ``history_dropout`` replaces both by rest (ω 0, the same direction and size)."""
        if self.history_noise > 0:
            shift = torch.randn_like(motion) * self.motion_std * self.history_noise
            shift[:, 6] = 0.0  # the size is measured onboard, not flown
            motion, motion_prev = motion + shift, motion_prev + shift
            motion = torch.cat([motion[:, :3], F.normalize(motion[:, 3:6], dim=1, eps=1e-6), motion[:, 6:]], 1)
            motion_prev = torch.cat([motion_prev[:, :3], F.normalize(motion_prev[:, 3:6], dim=1, eps=1e-6),
                                     motion_prev[:, 6:]], 1)
        if self.history_dropout > 0:
            drop = (torch.rand(motion.shape[0], 1, device=motion.device) < self.history_dropout).to(motion.dtype)
            rest = torch.cat([torch.zeros_like(motion[:, :3]), motion[:, 3:]], 1)
            motion = drop * rest + (1 - drop) * motion
            motion_prev = drop * rest + (1 - drop) * motion_prev
        return motion, motion_prev

    def loss_scale(self) -> tuple[Tensor, float | Tensor]:
        """(std (7,), direction weight) of the loss: the training std of the motions (the thesis), or with
        ``loss_units="delta"`` of their one-step changes, the direction term then per half the mean squared
        one-step change of the direction, so one typical change costs about 1 in every dimension."""
        if self.loss_units == "delta":
            return self.delta_std, self.dir_weight * 2.0 / self.delta_std[3:6].pow(2).mean()
        return self.motion_std, self.dir_weight

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """Eq. 4.15 (``proposed``) or the content term alone (``duan``); metrics on the content term."""
        ctx = self.context(batch["style_feature"], batch["fg_embed"], batch["bg_embed"])  # (B, 64)
        motion, motion_prev = batch["motion"], batch["motion_prev"]
        if self.training:
            motion, motion_prev = self.perturb_history(motion, motion_prev)
        demo = batch["style_motion"] if self.demo_motion else None
        pred = self.act(ctx, motion, motion_prev, demo)
        std, dir_weight = self.loss_scale()
        loss_c, metrics = motion_errors(pred, batch["motion_next"], std, dir_weight)
        metrics["loss_content"] = loss_c.detach()
        if "unroll_target" in batch:  # the next decisions on the predictor's own fed-back history
            loss_c = loss_c + self.unrolled_loss(batch, pred, motion)
            metrics["loss_unrolled"] = loss_c.detach()
        loss = loss_c
        if self.loss_kind == "proposed" and self.style_weight > 0:
            if self.style_context == "style":
                ctx = self.context(batch["style_feature"], batch["style_fg_embed"], batch["style_bg_embed"])
            pred_s = self.act(ctx, batch["style_motion"], batch["style_motion_prev"], demo)
            loss_s, _ = motion_errors(pred_s, batch["style_motion_next"], std, dir_weight)
            loss = loss_c + self.style_weight * loss_s
            metrics["loss_style"] = loss_s.detach()
        metrics["loss"] = loss.detach()
        return loss, metrics

    def unrolled_loss(self, batch: dict[str, Tensor], pred: Tensor, motion: Tensor) -> Tensor:
        """Sum of the content errors of decisions t+1 .. t+unroll-1, each fed the motion as onboard
        (`onboard.motion_feedback=predicted`): its own last ω and direction with the measured size. A drift
        that one-step training never sees (the true history is always given) costs here what it costs in flight."""
        total = pred.new_zeros(())
        prev, scale = motion, self.loss_scale()
        for j in range(batch["unroll_target"].shape[1]):
            fed = torch.cat([pred[:, :6], batch["unroll_size"][:, j:j + 1]], dim=1)
            ctx = self.context(batch["style_feature"], batch["unroll_fg_embed"][:, j], batch["unroll_bg_embed"][:, j])
            pred = self.act(ctx, fed, prev, batch["unroll_demo_motion"][:, j] if self.demo_motion else None)
            total = total + motion_errors(pred, batch["unroll_target"][:, j], *scale)[0]
            prev = fed
        return total

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        return {"motion_next": self(*self.forward_inputs(batch))}


class ConstantMotionBaseline(nn.Module):
    """Predicts a_{t+1} = a_t; no parameters, same forward signature as MotionPredictor (for eval)."""

    temporal_context = _context_offsets()
    window_spec = MotionPredictor.window_spec
    demo_motion = False  # reads no demo motion (forward_inputs: the five of the thesis' predictor)

    def __init__(self):
        super().__init__()
        # only so that its `loss` is in the same units as MotionPredictor's; the prediction ignores them
        self.register_buffer("motion_mean", torch.zeros(MOTION_DIM))
        self.register_buffer("motion_std", torch.ones(MOTION_DIM))
        self.register_buffer("delta_std", torch.ones(MOTION_DIM))

    normalization_keys = staticmethod(MotionPredictor.normalization_keys)
    compute_normalization = staticmethod(MotionPredictor.compute_normalization)

    def set_normalization(self, stats: dict[str, Tensor]) -> None:
        set_buffers(self, stats, self.normalization_keys())

    def forward(self, style_feature: Tensor, fg_embed: Tensor, bg_embed: Tensor, motion: Tensor,
                motion_prev: Tensor, demo_motion: Optional[Tensor] = None) -> Tensor:
        return motion.clone()

    forward_inputs = MotionPredictor.forward_inputs

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """The content-term error of the constant prediction (nothing to train)."""
        loss, metrics = motion_errors(self(*self.forward_inputs(batch)), batch["motion_next"], self.motion_std)
        metrics["loss"] = loss.detach()
        metrics["loss_content"] = loss.detach()
        return loss, metrics

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        return {"motion_next": self(*self.forward_inputs(batch))}

"""Filming-style feature extractor (thesis §4.4, Fig. 4.12, Eq. 4.13-4.14).

Step 2, snippet level: a video is cut into snippets of 8 frames with stride 4. Per snippet an LSTM
auto-encoder embeds the foreground feature (6 per frame: box cx, cy, w, h + cos θ, sin θ; 64 hidden)
and another the background grid motion field (8x8x2 = 128 per frame; 128 hidden). The embedding is the
encoder's final hidden state.
Step 3, video level: per branch a feature LSTM (80 hidden) gives c_t and an attention LSTM (80 hidden)
+ linear gives the temporal attention β_t over the snippet sequence; the branch feature is the
attention-weighted sum of c_t; the style feature v (160) concatenates FG and BG (Eq. 4.13). A linear
layer to 5 logits classifies the basic style.

Choices where the thesis is silent:
- Attention β_t = sigmoid(w^T a_t + b), one gate per snippet (not a softmax: with a softmax the L2
  penalty of Eq. 4.14, a sum of |β_t|, would be the constant 1; the penalty and the gate follow the
  temporal attention of Song et al.'s STA-LSTM that the equation mirrors). The weighted sum is divided
  by the number of valid snippets T so that v does not grow with the video length; without attention
  β_t = 1, i.e. the uniform average over the valid snippets.
- Loss = cross-entropy + λ1/T Σ|β_FG| + λ2/T Σ|β_BG| (λ1 = λ2 = 0.01, per video, batch mean) +
  ``recon_weight`` · reconstruction MSE of the two snippet auto-encoders (trained jointly, weight 1).
  The auto-encoder decoder is an LSTM fed the embedding at each of the 8 steps + a linear read-out,
  reconstructing the normalised snippet in forward time order.
- Variable snippet counts: ``snippet_mask`` (B, S), true = real snippet; real snippets come first
  (right padding), so padding never reaches the (unidirectional) LSTM states of real snippets.
- Variants (Table 4.7) by ``use_fg`` / ``use_bg`` / ``use_attention``; single-branch configs double the
  hidden sizes (snippet and video LSTMs) so the style feature stays 160-dim. A disabled branch yields an
  empty (B, S, 0) embedding and a zero-width feature.
- ``pooling="attention_norm"`` (the config's default; not the thesis): v = Σβ_t c_t / Σβ_t, so the gates can put the
  weight on a few snippets (the thesis' ``"attention"`` divides by T). ``pooling="last"``: the branch feature is the feature LSTM's
  output at the last real snippet instead of the β-weighted mean of c_t (β is still computed and
  penalised, but does not weigh anything). A unidirectional c_t only knows snippets up to t, so the mean
  weighs early snippets most; the style a fly-through shows only at its pass, late in the clip, is then
  outvoted (README: held-out accuracy on rendered clips up, real clips down).
- ``fg_frame="snippet_turn"`` (the config's default; the thesis reads ``"screen"``, the constructor's default, so
  checkpoints saved before the option load as they were trained): per snippet, the box as its moves
  from the snippet's first frame (centre change, log w and h ratio) and the orientation as its turn from the
  snippet's mean direction. Where operators keep the subject, how large it is (distance, lens) and which way a
  2D lift says it faces (front and back confused) do not tell the style; rendered clips centre the subject
  and know its facing, so a network reading them as given fails on real clips (README). ``"snippet"``: the
  box so, the orientation as given.
- ``fg_keep`` (default all six): the fg dims the network sees, the others zeroed after normalisation
  (inside the module, so onboard too). ``[2, 3]``, the box size alone, names 6 of 7 real dev clips like
  BG-only; with the box position the foreground branch reads real follows as fly-throughs (README).
- ``framing_jitter`` (training only, default 0): the subject's screen position moves per clip (offset +
  slow sinusoid). Alone it does not make the foreground branch transfer; with the orientation left out
  too (``fg_keep=[0, 1, 2, 3]``) it does, at BG-only's rendered accuracy (README).
- Normalisation: buffers ``fg_mean``/``fg_std`` (6,) and ``bg_scale`` (2,) (RMS of u and v motion,
  zero mean so a horizontal flip stays a sign change), from the training split.

Batch (§4): ``fg_snippets`` (B, S, 8, 6), ``bg_snippets`` (B, S, 8, 128) (``observation.bg_motion``
(2, 8, 8) flattened: 64 u then 64 v), ``snippet_mask`` (B, S) bool, ``style`` (B,) int64.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mimicam.models.layers import Moments, masked_mean, set_buffers

FG_DIM, BG_DIM, N_STYLES = 6, 128, 5
POOLINGS = ("attention", "last", "attention_norm")
FG_FRAMES = ("screen", "snippet", "snippet_turn")
MIN_BOX = 1e-3  # smallest box side (share of the frame) in the snippet frame's log sizes: an empty box stays finite
SNIPPET_LENGTH, SNIPPET_STRIDE = 8, 4


class SnippetAutoencoder(nn.Module):
    """LSTM auto-encoder of one snippet: (N, L, D) -> embedding (N, H) -> reconstruction (N, L, D)."""

    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.encoder = nn.LSTM(in_dim, hidden, batch_first=True)
        self.decoder = nn.LSTM(hidden, hidden, batch_first=True)
        self.readout = nn.Linear(hidden, in_dim)

    def forward(self, x: Tensor) -> Tensor:
        """Embedding (N, H) = final encoder hidden state."""
        _, (h, _) = self.encoder(x)
        return h[-1]

    def decode(self, z: Tensor, length: int) -> Tensor:
        y, _ = self.decoder(z.unsqueeze(1).expand(-1, length, -1).contiguous())  # (N, L, H)
        return self.readout(y)  # (N, L, D)


class AttentionBranch(nn.Module):
    """Video-level feature LSTM + temporal attention LSTM of one branch (FG or BG)."""

    __constants__ = ["use_attention", "last", "norm"]  # the attention branch is compiled out when off

    def __init__(self, in_dim: int, hidden: int, use_attention: bool, pooling: str = "attention"):
        super().__init__()
        self.use_attention = use_attention
        self.norm = pooling == "attention_norm"  # divide by Σβ instead of the snippet count: β can pick a few snippets
        self.last = pooling == "last"  # the feature at the last real snippet instead of the β-weighted mean
        self.feature = nn.LSTM(in_dim, hidden, batch_first=True)
        if use_attention:
            self.attention = nn.LSTM(in_dim, hidden, batch_first=True)
            self.gate = nn.Linear(hidden, 1)

    def forward(self, emb: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """emb (B, S, E), mask (B, S) float -> branch feature (B, H), β (B, S) (0 on padding)."""
        c, _ = self.feature(emb)  # (B, S, H)
        if self.use_attention:
            a, _ = self.attention(emb)  # (B, S, H)
            beta = torch.sigmoid(self.gate(a)).squeeze(-1) * mask  # (B, S)
        else:
            beta = mask
        n = mask.sum(dim=1, keepdim=True).clamp(min=1.0)  # (B, 1)
        if self.last:  # real snippets come first: the last one is at n - 1
            idx = (n.long() - 1).view(-1, 1, 1).expand(-1, 1, c.shape[2])  # (B, 1, H)
            return c.gather(1, idx).squeeze(1), beta
        if self.norm:
            n = beta.sum(dim=1, keepdim=True).clamp(min=1e-6)
        v = (beta.unsqueeze(-1) * c).sum(dim=1) / n  # (B, H)
        return v, beta


class StyleExtractor(nn.Module):
    """Style feature extractor g_φ with the 5-way classifier (6-way with `other`, clips of no style, a
    departure for real footage: README); forward returns the style logits."""

    __constants__ = ["use_fg", "use_bg", "use_attention"]  # disabled branches are compiled out
    temporal_context = {"observation.fg": list(range(SNIPPET_LENGTH)),
                        "observation.bg_motion": list(range(SNIPPET_LENGTH))}
    #: windows: one sample = one whole episode cut into snippets (offsets above are within a snippet);
    #: the one snippet definition, read by the windows (`mimicam.datasets.windows.StyleData.from_spec`)
    window_spec = {"unit": "episode", "snippet_length": SNIPPET_LENGTH, "snippet_stride": SNIPPET_STRIDE}

    def __init__(self, use_fg: bool = True, use_bg: bool = True, use_attention: bool = True,
                 fg_hidden: int = 64, bg_hidden: int = 128, video_hidden: int = 80,
                 n_styles: int = N_STYLES, lambda_fg: float = 0.01, lambda_bg: float = 0.01,
                 recon_weight: float = 1.0, pooling: str = "attention", fg_keep: list[int] | None = None,
                 framing_jitter: float = 0.0, fg_frame: str = "screen", bg_floor: float = 0.0):
        super().__init__()
        if fg_frame not in FG_FRAMES:
            raise ValueError(f"StyleExtractor: fg_frame {fg_frame!r}; expected one of {FG_FRAMES}")
        self.fg_frame = fg_frame
        if not bg_floor >= 0.0:
            raise ValueError(f"StyleExtractor: bg_floor {bg_floor}; expected >= 0 (0: off)")
        self.bg_floor = float(bg_floor)  # > 0: each snippet's background motion over its RMS, at least this
        self.min_box = MIN_BOX
        self.framing_jitter = float(framing_jitter)  # training only: see jitter_framing
        if not (use_fg or use_bg):
            raise ValueError("StyleExtractor needs at least one of use_fg / use_bg")
        if pooling not in POOLINGS:
            raise ValueError(f"StyleExtractor: pooling {pooling!r}; expected one of {POOLINGS}")
        self.use_fg, self.use_bg, self.use_attention = use_fg, use_bg, use_attention
        self.fg_hidden = fg_hidden if use_fg else 0
        self.bg_hidden = bg_hidden if use_bg else 0
        self.style_dim = video_hidden * (int(use_fg) + int(use_bg))
        self.lambda_fg, self.lambda_bg, self.recon_weight = lambda_fg, lambda_bg, recon_weight
        if use_fg:
            self.fg_snippet = SnippetAutoencoder(FG_DIM, fg_hidden)
            self.fg_video = AttentionBranch(fg_hidden, video_hidden, use_attention, pooling)
        if use_bg:
            self.bg_snippet = SnippetAutoencoder(BG_DIM, bg_hidden)
            self.bg_video = AttentionBranch(bg_hidden, video_hidden, use_attention, pooling)
        if n_styles not in (N_STYLES, N_STYLES + 1):
            raise ValueError(f"StyleExtractor: n_styles {n_styles}; expected {N_STYLES} (the five styles) or "
                             f"{N_STYLES + 1} (and `other`, clips of no style: recipe.data.other_roots)")
        self.n_styles = n_styles
        self.classifier = nn.Linear(self.style_dim, n_styles)
        self.register_buffer("fg_mean", torch.zeros(FG_DIM))
        self.register_buffer("fg_std", torch.ones(FG_DIM))
        self.register_buffer("bg_scale", torch.ones(2))
        keep = list(range(FG_DIM)) if fg_keep is None else [int(i) for i in fg_keep]
        if not keep or any(not 0 <= i < FG_DIM for i in keep):
            raise ValueError(f"StyleExtractor: fg_keep {fg_keep!r}; expected a non-empty list of fg dims "
                             f"0..{FG_DIM - 1}")
        # fg dims the network sees (the rest are zero after normalisation, onboard too): 0-3 the box, 4-5 the
        # body orientation
        self.register_buffer("fg_weight", torch.zeros(FG_DIM).index_fill_(0, torch.tensor(keep), 1.0),
                             persistent=False)  # from fg_keep (the config): checkpoints without it load

    # -- normalisation ---------------------------------------------------------------------------
    @staticmethod
    def normalization_keys() -> list[str]:
        return ["fg_mean", "fg_std", "bg_scale"]

    def compute_normalization(self, batches: Iterable[dict[str, Tensor]]) -> dict[str, Tensor]:
        """FG mean/std per dim and BG RMS per motion component over the real snippets."""
        fg, bg = Moments(FG_DIM), Moments(2)
        for b in batches:
            mask = b["snippet_mask"].bool()
            fg.update(self.fg_in_frame(b["fg_snippets"][mask]))  # (n, 8, 6)
            bgm = b["bg_snippets"][mask]  # (n, 8, 128)
            bg.update(bgm.reshape(-1, 2, 64).transpose(1, 2))  # (.., 64, 2)
        return {"fg_mean": fg.mean(), "fg_std": fg.std(), "bg_scale": bg.rms()}

    def set_normalization(self, stats: dict[str, Tensor]) -> None:
        set_buffers(self, stats, self.normalization_keys())

    def fg_in_frame(self, fg: Tensor) -> Tensor:
        """fg (..., 8, 6) in the frame the network reads: as given (``screen``), or (``snippet``) the box
        centre minus its first frame's and log w, log h over the first frame's, so neither where the operator
        keeps the subject nor how large (distance, focal length) tells the style, only how it moves; and
        (``snippet_turn``) the orientation too as its turn from the snippet's mean direction."""
        if self.fg_frame == "screen":
            return fg
        eps = self.min_box
        pos = fg[..., :2] - fg[..., :1, :2]
        size = torch.log(fg[..., 2:4].clamp(min=eps)) - torch.log(fg[..., :1, 2:4].clamp(min=eps))
        turn = fg[..., 4:]
        if self.fg_frame == "snippet_turn":
            # the orientation relative to the snippet's mean direction: a 2D lift confuses front and back
            ref = fg[..., 4:].mean(dim=-2, keepdim=True)
            ref = ref / (ref * ref).sum(dim=-1, keepdim=True).sqrt().clamp(min=1e-6)
            c, s = fg[..., 4], fg[..., 5]
            rc, rs = ref[..., 0], ref[..., 1]
            turn = torch.stack([c * rc + s * rs, s * rc - c * rs], dim=-1)
        return torch.cat([pos, size, turn], dim=-1)

    def _normalize(self, fg_snippets: Tensor, bg_snippets: Tensor) -> tuple[Tensor, Tensor]:
        fg = (self.fg_in_frame(fg_snippets) - self.fg_mean) / self.fg_std * self.fg_weight  # (B, S, 8, 6)
        bg_scale = self.bg_scale.repeat_interleave(64)  # (128,) u block (64) then v block (64)
        bg = bg_snippets / bg_scale
        if self.bg_floor > 0.0:
            # the flow's pattern, not its speed: how fast the background moves is the camera's distance and
            # speed (high, far real drones are slow) more than its style; a snippet slower than the floor stays slow
            rms = bg.pow(2).mean(dim=-1, keepdim=True).mean(dim=-2, keepdim=True).sqrt()  # (B, S, 1, 1)
            bg = bg / rms.clamp(min=self.bg_floor)
        return fg, bg

    # -- network ---------------------------------------------------------------------------------
    @torch.jit.export
    def embed_snippets(self, fg_snippets: Tensor, bg_snippets: Tensor) -> tuple[Tensor, Tensor]:
        """Snippet embeddings: fg (B, S, 64), bg (B, S, 128) (zero-width for a disabled branch)."""
        B, S = fg_snippets.shape[0], fg_snippets.shape[1]
        fg, bg = self._normalize(fg_snippets, bg_snippets)
        fg_embed = torch.zeros(B, S, 0, dtype=fg.dtype, device=fg.device)
        bg_embed = torch.zeros(B, S, 0, dtype=bg.dtype, device=bg.device)
        if self.use_fg:
            fg_embed = self.fg_snippet(fg.flatten(0, 1)).view(B, S, -1)
        if self.use_bg:
            bg_embed = self.bg_snippet(bg.flatten(0, 1)).view(B, S, -1)
        return fg_embed, bg_embed

    @torch.jit.export
    def encode(self, fg_snippets: Tensor, bg_snippets: Tensor, snippet_mask: Tensor
               ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Style feature v (B, 160), β_FG (B, S), β_BG (B, S), fg_embed, bg_embed (B, S, *).

        The β of a disabled branch is all zeros."""
        fg_embed, bg_embed = self.embed_snippets(fg_snippets, bg_snippets)
        mask = snippet_mask.to(fg_embed.dtype)  # (B, S)
        parts: list[Tensor] = []
        beta_fg = torch.zeros_like(mask)
        beta_bg = torch.zeros_like(mask)
        if self.use_fg:
            v_fg, beta_fg = self.fg_video(fg_embed, mask)
            parts.append(v_fg)
        if self.use_bg:
            v_bg, beta_bg = self.bg_video(bg_embed, mask)
            parts.append(v_bg)
        return torch.cat(parts, dim=1), beta_fg, beta_bg, fg_embed, bg_embed

    @torch.jit.export
    def style_feature(self, fg_snippets: Tensor, bg_snippets: Tensor, snippet_mask: Tensor) -> Tensor:
        """Style feature v (B, 160), Eq. 4.13."""
        return self.encode(fg_snippets, bg_snippets, snippet_mask)[0]

    @torch.jit.export
    def attention(self, fg_snippets: Tensor, bg_snippets: Tensor, snippet_mask: Tensor
                  ) -> tuple[Tensor, Tensor]:
        """Temporal attention (β_FG, β_BG), each (B, S), for plots like the thesis' Fig. 4.17."""
        out = self.encode(fg_snippets, bg_snippets, snippet_mask)
        return out[1], out[2]

    def forward(self, fg_snippets: Tensor, bg_snippets: Tensor, snippet_mask: Tensor) -> Tensor:
        """fg (B, S, 8, 6), bg (B, S, 8, 128), mask (B, S) -> style logits (B, 5)."""
        return self.classifier(self.style_feature(fg_snippets, bg_snippets, snippet_mask))

    # -- training / eval -------------------------------------------------------------------------
    def forward_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        return batch["fg_snippets"], batch["bg_snippets"], batch["snippet_mask"]

    def jitter_framing(self, fg_snippets: Tensor) -> Tensor:
        """Training only: the subject's screen position (fg dims 0-1) moves by a constant offset and a slow
        sinusoid per clip and axis (each up to ``framing_jitter`` of the frame, period 8-40 frames), the
        same at a frame in every snippet that holds it. A rendered camera keeps its subject centred, an
        operator does not; the extractor should not read that as style (README)."""
        B, S, L = fg_snippets.shape[0], fg_snippets.shape[1], fg_snippets.shape[2]
        t = (torch.arange(S).view(1, S, 1, 1) * SNIPPET_STRIDE + torch.arange(L).view(1, 1, L, 1)).to(fg_snippets)
        amp = torch.rand(B, 1, 1, 2).to(fg_snippets) * self.framing_jitter
        period = 8.0 + 32.0 * torch.rand(B, 1, 1, 2).to(fg_snippets)
        phase = 2 * math.pi * torch.rand(B, 1, 1, 2).to(fg_snippets)
        offset = (2 * torch.rand(B, 1, 1, 2) - 1).to(fg_snippets) * self.framing_jitter  # where the operator keeps it
        drift = offset + amp * torch.sin(2 * math.pi * t / period + phase)  # (B, S, L, 2)
        return torch.cat([fg_snippets[..., :2] + drift, fg_snippets[..., 2:]], dim=-1)

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """Eq. 4.14 + the joint auto-encoder reconstruction term (see the module docstring)."""
        fg_s, bg_s, snippet_mask = self.forward_inputs(batch)
        if self.training and self.framing_jitter > 0:
            fg_s = self.jitter_framing(fg_s)
        v, beta_fg, beta_bg, fg_embed, bg_embed = self.encode(fg_s, bg_s, snippet_mask)
        logits = self.classifier(v)  # (B, 5)
        target = batch["style"].long().view(-1)
        if bool((target >= self.n_styles).any()):
            raise ValueError(f"StyleExtractor: a sample of class {int(target.max())} (other: clips of no style) for a "
                             f"{self.n_styles}-way classifier; train with model.n_styles={N_STYLES + 1}")
        loss_ce = F.cross_entropy(logits, target)
        mask = snippet_mask.to(v.dtype)  # (B, S)
        n = mask.sum(dim=1).clamp(min=1.0)  # (B,) T per video
        zero = v.new_zeros(())
        loss_att_fg, loss_att_bg, loss_rec_fg, loss_rec_bg = zero, zero, zero, zero
        fg_n, bg_n = self._normalize(fg_s, bg_s)
        L = fg_s.shape[2]
        real = snippet_mask.bool()
        if self.use_fg:
            if self.use_attention:
                loss_att_fg = self.lambda_fg * (beta_fg.abs().sum(1) / n).mean()
            rec = self.fg_snippet.decode(fg_embed[real], L)  # (n, 8, 6)
            loss_rec_fg = F.mse_loss(rec, fg_n[real])
        if self.use_bg:
            if self.use_attention:
                loss_att_bg = self.lambda_bg * (beta_bg.abs().sum(1) / n).mean()
            rec = self.bg_snippet.decode(bg_embed[real], L)  # (n, 8, 128)
            loss_rec_bg = F.mse_loss(rec, bg_n[real])
        loss = loss_ce + loss_att_fg + loss_att_bg + self.recon_weight * (loss_rec_fg + loss_rec_bg)
        with torch.no_grad():
            acc = (logits.argmax(dim=1) == target).float().mean()
            mean_beta = masked_mean(beta_fg + beta_bg, mask) / (int(self.use_fg) + int(self.use_bg))
        return loss, {"loss": loss.detach(), "loss_ce": loss_ce.detach(), "accuracy": acc,
                      "loss_att_fg": loss_att_fg.detach(), "loss_att_bg": loss_att_bg.detach(),
                      "loss_recon_fg": loss_rec_fg.detach(), "loss_recon_bg": loss_rec_bg.detach(),
                      "mean_attention": mean_beta}

    @torch.no_grad()
    def embed_clip(self, fg, bg) -> dict[str, np.ndarray]:
        """Embeddings of one whole clip (numpy in, numpy out; puts the model in eval mode).

        fg (T, 6) ``observation.fg``, bg (T, 2, 8, 8) ``observation.bg_motion`` (or (T, 128)) ->
        {"fg": (S, 64) and "bg": (S, 128) snippet embeddings, "style": (160,) style feature v}, S snippets
        of ``window_spec`` (zero-width arrays for a disabled branch). The motion stage's embedding step.
        """
        fg_s, bg_s = clip_snippets(fg, bg, self.window_spec["snippet_length"], self.window_spec["snippet_stride"])
        fg_t, bg_t = torch.from_numpy(fg_s)[None], torch.from_numpy(bg_s)[None]  # (1, S, 8, 6), (1, S, 8, 128)
        mask = torch.ones(1, fg_s.shape[0], dtype=torch.bool)
        self.eval()
        fg_e, bg_e = self.embed_snippets(fg_t, bg_t)
        feat = self.style_feature(fg_t, bg_t, mask)
        return {"fg": fg_e[0].numpy(), "bg": bg_e[0].numpy(), "style": feat[0].numpy()}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Class probabilities (B, n_styles: `geometry.STYLE_CLASSES` order), predicted style (B,), style feature (B, 160), attention (B, S)."""
        v, beta_fg, beta_bg, fg_embed, bg_embed = self.encode(*self.forward_inputs(batch))
        prob = torch.softmax(self.classifier(v), dim=1)
        return {"probabilities": prob, "style": prob.argmax(dim=1), "style_feature": v,
                "attention_fg": beta_fg, "attention_bg": beta_bg, "fg_embed": fg_embed, "bg_embed": bg_embed}


def snippet_starts(n_frames: int, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE) -> list[int]:
    """First frame of every full snippet of a video of `n_frames` frames (thesis: length 8, stride 4)."""
    return list(range(0, n_frames - length + 1, stride))


def cut_snippets(x, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE):
    """(T, ...) array → (S, length, ...) overlapping snippets, S = 1 + (T - length) // stride (the one cutter)."""
    starts = snippet_starts(len(x), length, stride)
    if not starts:
        raise ValueError(f"a clip of {len(x)} frames is shorter than one snippet ({length} frames)")
    return np.stack([x[s:s + length] for s in starts])


def clip_snippets(fg, bg, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE):
    """The extractor's inputs of one clip: fg (T, 6), bg (T, 2, 8, 8) or (T, 128) -> float32
    fg_snippets (S, length, 6), bg_snippets (S, length, 128) (bg flattened: 64 u then 64 v)."""
    fg = np.asarray(fg).astype(np.float32)
    bg = np.asarray(bg).astype(np.float32)
    return cut_snippets(fg, length, stride), cut_snippets(bg.reshape(len(bg), -1), length, stride)


def snippet_last_frame(s, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE):
    """Frame index of the last frame of snippet s (int or array): s * stride + length - 1."""
    return s * stride + length - 1

# Filming-style feature extractor (thesis §4.4, Table 4.7), the family's base and default: FG+BG+Att.
# The ablations inherit it (`defaults: [style, _self_]`) and set only what differs:
#   style_fg_bg_att (this model, by its table name), style_fg_bg, style_fg_only, style_bg_only.
_target_: mimicam.models.style_extractor.StyleExtractor
variant: fg_bg_att            # what this run is called in checkpoints and reports (not a constructor argument)
use_fg: true
use_bg: true
use_attention: true
fg_hidden: 64        # snippet auto-encoder, foreground
bg_hidden: 128       # snippet auto-encoder, background
video_hidden: 80     # video-level feature / attention LSTMs (per branch)
n_styles: 5
lambda_fg: 0.01      # λ1 of Eq. 4.14
lambda_bg: 0.01      # λ2
recon_weight: 1.0    # auto-encoder reconstruction, trained jointly
pooling: attention_norm  # video level: attention_norm (Σβc_t / Σβ, default) | attention (thesis: Σβc_t / T) | last
                         # (c_t of the last snippet). README: the thesis' mean lets a clip's early snippets outvote its end
fg_keep: null        # fg dims the network sees (null: all 6; 0-3 the box, 4-5 the body orientation). README: [2, 3],
                     # the box size alone, names 6 of 7 real dev clips (as BG-only) at 0.86 rendered
framing_jitter: 0.0  # training only: the subject's screen position moves by up to this share of the frame (operators
                     # do not centre it as the renderer does). README: alone, 0.1 / 0.2 did not make FG transfer;
                     # 0.2 with fg_keep [0, 1, 2, 3] names 6 of 7 real dev clips in 3 seeds, at BG-only's 0.86 rendered
                     # (measured in the screen frame; in the snippet frames its offset cancels, only the drift is seen)
fg_frame: snippet_turn  # snippet_turn (default): per snippet, the box's moves from its first frame (position change,
                        # log size ratio) and the orientation's turn from the snippet's mean direction | snippet: the
                        # box so, the orientation as given | screen (thesis): both as given. README: real operators do
                        # not centre the subject and a 2D lift confuses front and back; neither is the style
bg_floor: 0.0        # > 0: each snippet's background motion divided by its RMS (in bg_scale units), at least this
                     # much (slower snippets stay slow): the flow's pattern, not its speed. 0 (default): bg_scale only

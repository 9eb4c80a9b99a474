# Filming-style feature extractor (thesis §4.4), variant FG+BG (uniform average over snippets) (Table 4.7).
_target_: mimicam.models.style_extractor.StyleExtractor
use_fg: true
use_bg: true
use_attention: false
fg_hidden: 64        # snippet auto-encoder, foreground
bg_hidden: 128       # snippet auto-encoder, background
video_hidden: 80     # video-level feature / attention LSTMs (per branch)
n_styles: 5
lambda_fg: 0.01      # λ1 of Eq. 4.14
lambda_bg: 0.01      # λ2
recon_weight: 1.0    # auto-encoder reconstruction, trained jointly

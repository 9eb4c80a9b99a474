# Filming-style feature extractor, variant BG-only (Table 4.7): video-level LSTMs doubled so the feature stays 160.
defaults:
  - style
  - _self_
variant: bg_only
use_fg: false
use_attention: false
video_hidden: 160

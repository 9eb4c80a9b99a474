# Filming-style feature extractor, variant FG-only (Table 4.7): video-level LSTMs doubled so the feature stays 160.
defaults:
  - style
  - _self_
variant: fg_only
use_bg: false
use_attention: false
video_hidden: 160

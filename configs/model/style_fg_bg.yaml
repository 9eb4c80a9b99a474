# Filming-style feature extractor, variant FG+BG (Table 4.7): uniform average over snippets, no attention.
defaults:
  - style
  - _self_
variant: fg_bg
use_attention: false

# Filming-style feature extractor, variant FG+BG+Att (Table 4.7): the base `style.yaml` as it is,
# under its table name (every variant file names its variant itself).
defaults:
  - style
  - _self_
variant: fg_bg_att

# Rendered clips of no style (issue #16): the world, subjects and lenses of synthetic_real.yaml, filmed by a
# hovering drone (slow drift, panning after the subject; the `other` dev clip, person9, is one) or by random
# waypoints, each path kept only when it passes none of the five geometric tests (style_tests.py). Style id
# -1; the style extractor learns them as its sixth class, `other` (recipe.data.other_roots).
#   mimicam-synth dataset=synthetic_other out_dir=data/synthetic_other
defaults:
  - synthetic_real
  - _self_
camera: other
mixed_fraction: 0.0

# Baseline of thesis Table 4.2: the same world and subjects, filmed with random smooth camera motion
# (random waypoints around the subject, framing it loosely). Style id -1, styles ["random"].
defaults:
  - synthetic
  - _self_
camera: random
mixed_fraction: 0.0

# Synthetic aerial clips of one moving person filmed in the five drone styles (issue #3).
# Built with hydra.utils.instantiate → mimicam.datasets.synthetic.generate.SyntheticDataset.
_target_: mimicam.datasets.synthetic.generate.SyntheticDataset
n_clips: ${size.n_clips}
clip_seconds: ${size.clip_seconds}
fps: ${size.render_fps}
width: ${size.width}
height: ${size.height}
hfov_deg: 70.0
workers: ${size.workers}
camera: styles                 # styles: the five basic styles + mixes; random: random camera motion
styles: [fly-by, fly-through, follow, orbiting, super-dolly]
style_weights: null            # relative frequency of each single-style clip (null: equal)
mixed_fraction: 0.2            # fraction of clips mixing 2-3 consecutive styles
max_mixed_styles: 3
transition_seconds: 1.5        # shortest style transition (longer when the camera must travel far)
subject_height: [1.6, 1.9]     # metres, uniform
motions:
  bvh_dir: null                # null: <repo>/../shared/data/mocap (procedural only, with a warning, if absent)
  bvh_files: null              # explicit list of .bvh files (overrides bvh_dir)
  bvh_fraction: 0.4            # share of clips animated from BVH files
  procedural: [stand_turn, walk, run, jump, gesture]
  aliases: {}                  # extra joint-name aliases per body joint, e.g. {l_shoulder: [LArm]}
  up_axis: auto                # auto: the file axis along which head and feet are farthest apart; or x/y/z/-y ...
limits:
  v_max: 8.0                   # m/s
  a_max: 4.0                   # m/s^2
  safety_distance: 2.0         # m from the skeleton centre
  fly_through_distance: null   # null: the safety distance; smaller lets fly-through pass closer
  min_height: 0.5
world:
  n_objects: 40
  area: 40.0                   # metres: side of the square where objects are scattered (grown to fit the path)
  texture_size: 2048
  texel: 0.03                  # metres per ground texel (the texture tiles)
  materials: null              # subset of [grass, gravel, tiles, sand, asphalt]; null: all
effects:
  shake_deg: 0.15              # camera jitter (part of the GT pose)
  noise_sigma: 1.0             # pixel noise, grey levels
  motion_blur: 0.0             # blend weight of the previous frame
lens:
  k1: 0.0                      # radial distortion of the rendered frames (colmap SIMPLE_RADIAL / OpenCV k1, per
                               # focal-normalised radius²; < 0 barrel); gt.npz keeps the pinhole K (datasets/synthetic/lens.py)

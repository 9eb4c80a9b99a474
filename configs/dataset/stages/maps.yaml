# Stage 3 (maps): DIS flow maps, KLT grid motion field, keypoint maps, small RGB, fg feature.
_target_: mimicam.datasets.maps.MapsStage
dis_preset: fast        # ultrafast | fast | medium (cell means agree within 0.01 cell on fixtures)
grid: 8                 # KLT motion field grid (8 x 8, thesis)
max_corners: 400
min_distance: 8
fb_max_px: 1.0          # forward-backward KLT check, pixels
empty: nearest          # empty grid cells: nearest filled cell | zero
exclude_subject: false  # thesis uses the whole image; true drops tracks starting in the subject box
sigma: 1.0              # keypoint Gaussian σ in cells
filled: draw            # filled keypoints (confidence 0): draw at the filled position | zero map
progress: false

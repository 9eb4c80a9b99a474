# A LeRobot dataset written by `mimicam-build` (read with HF_HUB_OFFLINE=1 from a local root).
root: ${paths.built}/lerobot
repo_id: mimicam/synthetic

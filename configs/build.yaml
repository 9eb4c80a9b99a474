# Top-level config of `mimicam-build`.
defaults:
  - common
  - dataset: build_synthetic
  - _self_
  - optional experiment: null
  - optional debug: null
command: build
mode: build             # build | merge (merge the shard datasets of build_root)
shard: null             # "i/n": build clips[i::n] into <build_root>/shards/<i>-of-<n>
shards: null            # merge: number of shards to merge
source: null            # build_folder: the folder of real clips
build_root: ${paths.built}  # stage caches under stages/, the dataset under lerobot/
workers: ${size.workers}
progress: true
max_clips: null         # build only the first N clips found (smoke runs)

# Rendered clips that cover real aerial footage of people (issue #16): the five styles of synthetic.yaml,
# filmed farther, higher, with other lenses, faster subjects, more grounds, other people, compression and
# exposure changes. Every range is drawn per clip from the clip's seed (reproducible). Sources: "dev" =
# the UAV123 dev clips of ../shared/data/real (DEV_SET.md: person 17-136 px of 540, i.e. 3-25 % of the
# frame height, median ~12 %; water, lawn, plaza, beach, road; groups of 3); "issue" = issue #16's survey of
# web aerial clips (10-60 m out and up, person 3-15 % of the frame height).
#   mimicam-synth dataset=synthetic_real out_dir=data/synthetic_real
defaults:
  - synthetic
  - _self_
hfov_deg: [50.0, 95.0]           # uniform; issue: 50-95°. Consumer drone cameras are ~80-88° (24 mm-eq.), their
                                 # tele crops ~50-65°, action cameras' linear modes ~90-95° (makers' specs, not measured here)
framing:
  screen_height: [0.08, 0.45]    # log-uniform target subject height / frame height at the style's median distance
                                 # (the distance follows from the clip's focal length); with the altitude gain and
                                 # the passes' far ends the clips' median lands at ~10 % (dev median ~12 %)
  min_screen_height: 0.03        # 9 frames in 10 show the subject at >= 3 % (dev minimum; the camera comes closer if not, down to 1 m, then the motion is redrawn)
  max_distance: 60.0             # m; issue: up to ~60 m
  altitude_gain: [1.0, 2.5]      # log-uniform; heights beyond the distance scaling: elevation median 28°, up to ~68°
                                 # (synthetic.yaml: 15°, up to 41°; dev: person12, group1 from high above, wakeboard4
                                 # near top-down). Measured clip medians: distance 6-27 m (p5-p95, max 40), altitude 3-16 m
  max_altitude: 60.0             # m; issue: 10-60 m up (and under the 120 m legal ceiling of EU/US drone rules)
  aim_drift_deg: 5.0             # std of a smooth (~1 s) wander of the aim off the subject (a tenth in fly-through):
                                 # dev boxes move 0.18 box heights per 1/4 s, scripted aim 0.05-0.07, this ~0.15
limits:
  v_max: 20.0                    # m/s: a drone that keeps up with a towed rider (consumer drones: 15-21 m/s top speed)
  a_max: 5.0                     # m/s^2
motions:
  procedural: [stand_turn, walk, run, jump, gesture, ride]
  speeds:
    ride: [4.0, 15.0]            # m/s: cycling 4-8 (dev bike1), wakeboarding ~8-11, water-skiing up to ~15 (dev wakeboard3/4)
  on_water: [ride]               # a person on water is towed
world:
  materials: {grass: 1, lawn: 2, water: 2, tiles: 1.5, sand: 1, asphalt: 1.5, gravel: 0.5}   # weights; dev: 2/9
                                 # water, 1/9 lawn, 3/9 plaza or road, 1/9 beach (drop one: dataset.world.materials.water=0)
people:
  count: [0, 3]                  # others in view, uniform; dev: 4 of 9 clips show 2-3 people
  companions: 0.5                # share that walks with the subject (dev: groups of 3 walking or running together)
  distance: [3.0, 15.0]          # m from the subject where the others start
effects:
  exposure:
    gain: [0.7, 1.4]             # log-uniform exposure per clip (over- and under-exposed web clips)
    drift: 0.12                  # log std of the smooth auto-exposure drift within a clip (~2 s)
  compression:
    codecs: [none, jpeg, h264]   # per clip, uniform (on top of the mp4v file every clip is written as)
    jpeg_quality: [40, 90]       # dev frames are JPEG q85 of a 10 fps video
    h264_crf: [23, 35]           # libx264: 23 its default, 28-35 streaming / re-uploaded web clips

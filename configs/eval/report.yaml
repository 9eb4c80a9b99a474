# report.md of a run folder (source: null = this run's folder).
_target_: mimicam.eval.report.run
source: null

"""Which exported models the learned policies fly (read-only: nothing is trained here).

`style_ckpt` / `motion_ckpt` / `duan_ckpt` / `dagger_ckpt` / `literal_ckpt` given: used as they are (an exported `.pt`, or a checkpoint
folder / training root exported on the fly with the exporter's parity check). Not given: found under
`ckpt_root` by `mimicam.eval.runs.find_runs` from each checkpoint's identity (`run`): the style
extractor of variant fg_bg_att, the motion predictors of variants proposed / duan / dagger / literal, all without held-out
styles, the lowest seed; a motion run trained on the chosen style extractor is preferred. A model that
is neither given nor found skips its policy with a message naming the `mimicam-train` command that
makes it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from mimicam.eval.flight.fly import CHAIN, LEARNED
from mimicam.eval.flight.sim import FlightError
from mimicam.eval.runs import FLIGHT_MOTION_ARGS as MOTION_ARGS  # policy -> the eval key of its predictor

STYLE_VARIANT = "fg_bg_att"
#: policy -> motion predictor variant
MOTION_RUNS = {"proposed": "proposed", "duan": "duan", "dagger": "dagger", "literal": "literal"}


#: the checkpoint of a training root that the policies fly: where training ended, as `mimicam-export`
#: ships it (configs/export.yaml `which`). Not the best-validation one: validation is the one-step error
#: with the true motion history, which a predictor that copies its input wins, so a motion run's `best` is
#: often an early epoch (the 600b346 demo's DAgger: step 79 of 1580; history dropout: step 94 of 940).
#: README (issue 17): that DAgger at its last step 0.43 -> 0.52 (not separable), lost - demo's 0.06 -> 0.00.
FLOWN = "last"


def export_if_needed(path: str | None, out_dir: Path, name: str, which: str | None = None) -> str | None:
    """An exported `.pt` as is; a checkpoint (or training root: `which`, None: FLOWN) exported with the
    parity check into out_dir."""
    if path is None:
        return None
    p = Path(path)
    if p.suffix == ".pt":
        if not p.is_file():
            raise FlightError(f"exported model {p} not found")
        return str(p)
    from mimicam.export.main import export_checkpoint
    from mimicam.export.torchscript import TorchScriptExporter

    which = FLOWN if which is None else which
    return str(export_checkpoint(p, TorchScriptExporter(), out=out_dir, name=name, which=which))


def _aliases(path: str | Path) -> set[Path]:
    """A checkpoint root or folder, and the folders its `last` / `best` pointers name (absolute)."""
    from mimicam.core import checkpoint as ck

    out = {Path(path).resolve()}
    for which in (ck.LAST, ck.BEST):
        try:
            out.add(ck.resolve_checkpoint(path, which).resolve())
        except ck.CheckpointError:
            pass
    return out


def same_checkpoint(a: str | Path | None, b: str | Path | None) -> bool:
    """Whether two paths name the same trained model (a root and the checkpoint folder it points at match)."""
    return a is not None and b is not None and bool(_aliases(a) & _aliases(b))


def find_style(ckpt_root: str | None) -> str | None:
    """The checkpoint root of the style extractor the flight uses (fg_bg_att, no held-out style, lowest seed)."""
    from mimicam.eval import runs

    found = runs.plain_runs(ckpt_root, "style", STYLE_VARIANT)
    return str(found[0]["path"]) if found else None


def find_motion(ckpt_root: str | None, variant: str, style_ckpt: str) -> str | None:
    """The checkpoint root of a motion predictor of `variant` (no held-out style), trained on `style_ckpt`
    if one is, else the lowest seed (with a warning: its style features may not be this extractor's)."""
    from mimicam.eval import runs

    found = runs.plain_runs(ckpt_root, "motion", variant)
    if not found:
        return None
    match = [r for r in found if same_checkpoint(r["run"].get("style_ckpt"), style_ckpt)]
    if not match:
        print(f"[flight] warning: no {variant} motion predictor under {ckpt_root} was trained on {style_ckpt}; "
              f"using {found[0]['path']} (trained on {found[0]['run'].get('style_ckpt')})", file=sys.stderr)
    return str((match or found)[0]["path"])


def _command(spec, ckpt_root: str | None, dataset: dict | None, style_ckpt: str | None = None,
             extra: list[str] | None = None) -> str:
    """The `mimicam-train` command of a missing run: the same one `mimicam-eval task=plan` prints."""
    import shlex

    root = str(ckpt_root).rstrip("/") if ckpt_root else "checkpoints"
    ds = dataset or {}
    argv = spec.argv(root, ds.get("root") or "<dataset root>", ds.get("repo_id") or "mimicam/synthetic",
                     extra or [], style_ckpt=style_ckpt)
    tail = "" if ckpt_root else " and pass ckpt=checkpoints"
    return f"`{shlex.join(argv)}`{tail}"


def missing_style(ckpt_root: str | None, dataset: dict | None = None) -> str:
    from mimicam.eval.runs import RunSpec

    where = f"under ckpt={ckpt_root}" if ckpt_root else "(no style_ckpt and no ckpt given)"
    return (f"no style extractor ({STYLE_VARIANT}, no held-out styles) {where}; make it with "
            f"{_command(RunSpec('style', STYLE_VARIANT, 0), ckpt_root, dataset)}, or pass style_ckpt=...")


def missing_motion(policy: str, ckpt_root: str | None, style_ckpt: str, dataset: dict | None = None) -> str:
    from mimicam.eval.runs import RunSpec

    variant = MOTION_RUNS[policy]
    where = f"under ckpt={ckpt_root}" if ckpt_root else "(no ckpt given)"
    arg = MOTION_ARGS[policy]
    spec = RunSpec("motion", variant, 0, style=RunSpec("style", STYLE_VARIANT, 0))
    first = ("first `mimicam-eval task=rollouts ckpt=... tasks.rollouts.out_root=<rollouts>` (the proposed "
             "policy's labelled rollouts), then ") if policy == "dagger" else ""
    extra = ["recipe.data.extra_roots=[<rollouts>]"] if policy == "dagger" else []
    return (f"no {variant} motion predictor (no held-out styles) {where}; make it with "
            f"{first}{_command(spec, ckpt_root, dataset, style_ckpt, extra)}, or pass {arg}=...")


def trained_with(motion_ckpt: str, style_ckpt: str) -> str:
    """The style extractor checkpoint folder the motion predictor (a root: its FLOWN checkpoint) was
    trained on: its run's `style_checkpoint`; for runs from before that field, `style_ckpt`'s
    `last`, what the training's load_model resolved. The predictor's context inputs are that extractor's
    embeddings, so the onboard chain must use the same one (the best-validation style checkpoint of an
    early epoch is another network)."""
    from mimicam.core import checkpoint as ck
    from mimicam.core.runs import read_run

    p = Path(motion_ckpt)
    try:
        run = read_run(ck.resolve_checkpoint(p, FLOWN))
    except ck.CheckpointError:
        run = {}
    folder = run.get("style_checkpoint")
    if folder and Path(folder).is_dir():
        if Path(folder).resolve().parent != Path(style_ckpt).resolve():  # not one of the root's checkpoints
            print(f"[flight] {motion_ckpt} was trained on the style extractor {folder}, not {style_ckpt}: "
                  "flying it with the one it was trained on", file=sys.stderr)
        return str(folder)
    try:
        return str(ck.resolve_checkpoint(style_ckpt, ck.LAST))
    except ck.CheckpointError:  # nothing to resolve: the exporter says what is wrong with it
        return style_ckpt


def resolve_models(style_ckpt: str | None, motion_ckpt: str | None, duan_ckpt: str | None, *,
                   ckpt_root: str | None, export_dir: Path, dataset: dict | None = None,
                   dagger_ckpt: str | None = None, literal_ckpt: str | None = None,
                   policies: tuple[str, ...] = LEARNED
                   ) -> dict[str, tuple[str, str] | str]:
    """{"proposed": (style.pt, motion.pt) | why it is skipped, "duan": ..., "dagger": ..., "_style_ckpt":
    the style extractor used (or absent)} for the chain `policies` (fly.CHAIN); given paths first, then the
    runs found under `ckpt_root`. `constant` flies `export_constant`'s predictor with the style extractor
    of the first learned policy (or `style_ckpt`'s last checkpoint): it only needs one for set_demo."""
    if style_ckpt is None:
        style_ckpt = find_style(ckpt_root)
        if style_ckpt is None:
            return {m: missing_style(ckpt_root, dataset) for m in CHAIN if m in policies}
    style_ckpt = str(style_ckpt)
    exported_style = Path(style_ckpt).suffix == ".pt"
    out: dict[str, Any] = {}
    style_pts: dict[str, str] = {}  # style checkpoint folder -> its export
    given_by = {"proposed": motion_ckpt, "duan": duan_ckpt, "dagger": dagger_ckpt, "literal": literal_ckpt}
    for method in (m for m in LEARNED if m in policies):
        given = given_by[method]
        if given is None and exported_style:
            arg = MOTION_ARGS[method]
            out[method] = (f"no {method} motion predictor given: with an exported style_ckpt (.pt) pass {arg}=... "
                           "too (an exported file is not matched to the runs under ckpt)")
            continue
        if given is None:
            given = find_motion(ckpt_root, MOTION_RUNS[method], style_ckpt)
            if given is None:
                out[method] = missing_motion(method, ckpt_root, style_ckpt, dataset)
                continue
        if exported_style:
            pt = style_ckpt
        else:
            folder = trained_with(str(given), style_ckpt)
            if folder not in style_pts:
                style_pts[folder] = export_if_needed(folder, export_dir, "style_extractor" if not style_pts
                                                     else f"style_extractor_{len(style_pts)}", which="last")
            pt = style_pts[folder]
        out[method] = (pt, export_if_needed(str(given), export_dir, f"motion_{method}"))
    if "constant" in policies:
        pt = next((v[0] for v in out.values() if isinstance(v, tuple)), None)
        if pt is None:
            pt = style_ckpt if exported_style else export_if_needed(style_ckpt, export_dir, "style_extractor",
                                                                    which="last")
        out["constant"] = (pt, export_constant(export_dir))
    out["_style_ckpt"] = style_ckpt
    return out


def export_constant(out_dir: Path) -> str:
    """The constant-motion predictor (models/motion_predictor.ConstantMotionBaseline, no parameters)
    scripted to `out_dir/motion_constant.pt` (written atomically), the `constant` policy's predictor."""
    import torch

    from mimicam.models.motion_predictor import ConstantMotionBaseline

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "motion_constant.pt"
    tmp = path.with_suffix(".pt.tmp")
    torch.jit.script(ConstantMotionBaseline().eval()).save(str(tmp))
    tmp.replace(path)
    return str(path)

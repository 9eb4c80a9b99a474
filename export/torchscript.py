"""TorchScript export with an eager-vs-TorchScript parity check and an atomic write.

The written file carries three extra files: `config.json` (the checkpoint's config), `input_spec.json`
(names, shapes and dtypes of the forward arguments and outputs) and `version.json` (mimicam and torch
versions, export time). It loads with `torch.jit.load(path, _extra_files=...)` in a process that
has only torch, which is what the drone runs.
"""

from __future__ import annotations

import inspect
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

EXTRA_FILES = ("config.json", "input_spec.json", "version.json")


class ExportError(Exception):
    """A model that cannot be exported (neither scriptable nor traceable, or bad inputs)."""


class ExportParityError(ExportError):
    """TorchScript outputs differ from the eager model's by more than the tolerance."""


def _mimicam_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mimicam")
    except PackageNotFoundError:  # running from a source tree without an install
        return "unknown"


def flatten_outputs(out: Any, prefix: str = "output") -> dict[str, torch.Tensor]:
    """Name every tensor of a (nested) tensor / tuple / list / dict output: output, output_0, output.key."""
    if isinstance(out, torch.Tensor):
        return {prefix: out}
    if isinstance(out, (tuple, list)):
        flat: dict[str, torch.Tensor] = {}
        for i, o in enumerate(out):
            flat.update(flatten_outputs(o, f"{prefix}_{i}"))
        return flat
    if isinstance(out, dict):
        flat = {}
        for k, o in out.items():
            flat.update(flatten_outputs(o, f"{prefix}.{k}"))
        return flat
    raise ExportError(f"unsupported output type {type(out).__name__} (tensors, tuples, lists, dicts only)")


def forward_arg_names(model: torch.nn.Module, n: int) -> list[str]:
    """Names of the first n positional arguments of model.forward (input_i where unknown)."""
    try:
        params = [p.name for p in inspect.signature(model.forward).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        params = []
    return [params[i] if i < len(params) else f"input_{i}" for i in range(n)]


def _spec(t: torch.Tensor, name: str) -> dict[str, Any]:
    return {"name": name, "shape": list(t.shape), "dtype": str(t.dtype).replace("torch.", "")}


def check_parity(reference: dict[str, torch.Tensor], candidate: Any, atol: float, what: str) -> float:
    """Largest abs difference over all outputs; raises ExportParityError naming the worst output."""
    cand = flatten_outputs(candidate)
    if set(cand) != set(reference):
        raise ExportParityError(f"{what}: outputs {sorted(cand)} differ from eager outputs {sorted(reference)}")
    worst = 0.0
    for name, ref in reference.items():
        got = cand[name]
        if got.shape != ref.shape or got.dtype != ref.dtype:
            raise ExportParityError(f"{what}: output {name!r} is {tuple(got.shape)} {got.dtype}, "
                                    f"eager gives {tuple(ref.shape)} {ref.dtype}")
        if ref.numel() == 0:
            continue
        if ref.is_floating_point():
            finite = torch.isfinite(ref) == torch.isfinite(got)
            if not bool(finite.all()):
                raise ExportParityError(f"{what}: output {name!r} has NaN/inf where eager has none (or vice versa)")
            diff = float((got.double() - ref.double()).abs().nan_to_num(0.0).max())
        else:
            diff = float((got.long() - ref.long()).abs().max())
        if diff > atol:
            raise ExportParityError(f"{what}: output {name!r} max abs diff {diff:.3g} > {atol:.1g}")
        worst = max(worst, diff)
    return worst


def batch_variants(example_inputs: tuple[torch.Tensor, ...]) -> list[tuple[torch.Tensor, ...]]:
    """Single-sample slices (first and last row) of a batch, checked too for traced models: they catch
    traces that froze a data-dependent branch or the batch size (the drone runs with B = 1)."""
    sizes = {t.shape[0] if t.dim() else None for t in example_inputs}
    if len(sizes) != 1 or None in sizes or next(iter(sizes)) < 2:
        return []
    return [tuple(t[:1] for t in example_inputs), tuple(t[-1:] for t in example_inputs)]


def exported_methods(model: torch.nn.Module) -> list[str]:
    """Names of the model's @torch.jit.export methods (e.g. the style extractor's `embed_snippets`)."""
    from torch._jit_internal import FunctionModifiers

    names = []
    for name in sorted(dir(type(model))):
        fn = getattr(type(model), name, None)
        if callable(fn) and getattr(fn, "_torchscript_modifier", None) == FunctionModifiers.EXPORT:
            names.append(name)
    return names


def method_checks(model: torch.nn.Module, arg_names: list[str], example_inputs: tuple[torch.Tensor, ...]
                  ) -> dict[str, tuple[torch.Tensor, ...] | None]:
    """For each exported method, its inputs taken by name from forward's example inputs (None: not
    checkable from them, e.g. `act(context, motion)` whose `context` is an intermediate)."""
    by_name = dict(zip(arg_names, example_inputs))
    out: dict[str, tuple[torch.Tensor, ...] | None] = {}
    for name in exported_methods(model):
        params = [p.name for p in inspect.signature(getattr(model, name)).parameters.values()]
        out[name] = tuple(by_name[p] for p in params) if params and all(p in by_name for p in params) else None
    return out


def to_torchscript(model: torch.nn.Module, example_inputs: tuple[torch.Tensor, ...],
                   allow_trace: bool = True) -> tuple[torch.jit.ScriptModule, str]:
    """Script the model; fall back to tracing (with the trace checker) when scripting fails."""
    try:
        return torch.jit.script(model), "script"
    except Exception as script_err:
        if not allow_trace:
            raise ExportError(f"torch.jit.script failed: {script_err}") from script_err
        try:
            traced = torch.jit.trace(model, example_inputs, check_trace=True, strict=False)
        except Exception as trace_err:
            raise ExportError(f"neither script ({script_err}) nor trace ({trace_err}) worked") from trace_err
        return traced, "trace"


def export_model(model: torch.nn.Module, example_inputs: tuple[torch.Tensor, ...], out_path: str | Path,
                 extra: dict[str, Any] | None = None, atol: float = 1e-5, allow_trace: bool = True) -> Path:
    """Export `model` to TorchScript at `out_path` after checking eager vs TorchScript outputs.

    `extra["config"]` (any JSON-able dict) becomes config.json. Nothing is left at `out_path` when a
    check fails: the file is written under a temporary name, reloaded, re-checked, then renamed.
    """
    out_path = Path(out_path)
    extra = dict(extra or {})
    example_inputs = tuple(example_inputs)
    if not all(isinstance(t, torch.Tensor) for t in example_inputs):
        raise ExportError("example_inputs must be a tuple of tensors (forward takes tensors only)")
    model = model.eval()
    name = type(model).__name__
    with torch.no_grad():
        scripted, method = to_torchscript(model, example_inputs, allow_trace)
        # single-sample slices only for traces: scripting keeps control flow and shapes symbolic
        checks = [example_inputs] + (batch_variants(example_inputs) if method == "trace" else [])
        references = [{k: v.detach().clone() for k, v in flatten_outputs(model(*x)).items()} for x in checks]
        reference = references[0]
        for i, (x, ref) in enumerate(zip(checks, references)):
            check_parity(ref, scripted(*x), atol, f"{name} ({method}, {'batch' if i == 0 else f'sample slice {i}'})")
        arg_names = forward_arg_names(model, len(example_inputs))
        methods = method_checks(model, arg_names, example_inputs) if method == "script" else {}
        method_refs = {m: flatten_outputs(getattr(model, m)(*x)) for m, x in methods.items() if x is not None}
        for m, ref in method_refs.items():
            check_parity(ref, getattr(scripted, m)(*methods[m]), atol, f"{name}.{m} ({method})")

    spec = {"method": method, "atol": atol,
            "inputs": [_spec(t, n) for t, n in zip(example_inputs, arg_names)],
            "outputs": [_spec(t, n) for n, t in reference.items()],
            "methods": {m: {"inputs": [p.name for p in inspect.signature(getattr(model, m)).parameters.values()],
                            "checked": x is not None} for m, x in methods.items()}}
    version = {"mimicam": _mimicam_version(), "torch": torch.__version__,
               "exported_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "model_class": type(model).__name__,
               **{k: v for k, v in extra.items() if k != "config"}}
    files = {"config.json": json.dumps(extra.get("config", {}), indent=2, default=str),
             "input_spec.json": json.dumps(spec, indent=2),
             "version.json": json.dumps(version, indent=2, default=str)}

    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        torch.jit.save(scripted, str(tmp), _extra_files=files)
        loaded_files = {k: "" for k in EXTRA_FILES}
        reloaded = torch.jit.load(str(tmp), map_location="cpu", _extra_files=loaded_files)
        for k in EXTRA_FILES:
            if loaded_files[k] in ("", b""):
                raise ExportError(f"{tmp}: extra file {k} missing after reload")
        with torch.no_grad():
            for x, ref in zip(checks, references):
                check_parity(ref, reloaded(*x), atol, f"{name} (reloaded)")
            for m, ref in method_refs.items():
                check_parity(ref, getattr(reloaded, m)(*methods[m]), atol, f"{name}.{m} (reloaded)")
        os.replace(tmp, out_path)
    finally:
        tmp.unlink(missing_ok=True)
    return out_path


def read_extra_files(path: str | Path) -> dict[str, Any]:
    """The parsed extra JSON files of an exported model."""
    files = {k: "" for k in EXTRA_FILES}
    torch.jit.load(str(path), map_location="cpu", _extra_files=files)
    return {k: json.loads(v) for k, v in files.items()}


class TorchScriptExporter:
    """Hydra component (configs/export/torchscript.yaml): exports a model with fixed settings."""

    def __init__(self, atol: float = 1e-5, allow_trace: bool = True):
        self.atol = float(atol)
        self.allow_trace = bool(allow_trace)

    def __call__(self, model: torch.nn.Module, example_inputs: tuple[torch.Tensor, ...], out_path: str | Path,
                 extra: dict[str, Any] | None = None) -> Path:
        return export_model(model, example_inputs, out_path, extra, atol=self.atol, allow_trace=self.allow_trace)

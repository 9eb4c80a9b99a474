# TorchScript exporter (export/torchscript.py): parity tolerance and whether tracing may replace scripting.
_target_: mimicam.export.torchscript.TorchScriptExporter
atol: 1.0e-5
allow_trace: true

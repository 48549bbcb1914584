"""Export a trained network for the robot.

``python -m seqdeepipc.export ckpt_path=... [format=[torchscript,onnx]] [out_dir=...]``

Writes ``<name>.ts`` (``torch.jit.script`` of the eval-mode float32 network: ``forward(batch)``, the
per-frame ``encode_frame`` and the decision step ``decide``), ``manifest.json`` beside it (also embedded
in the ``.ts``) and, where the network allows and ``onnx`` + ``onnxruntime`` are installed, ``<name>.onnx``
of the full K-frame forward. Every file is checked against the eager network on a realistic non-zero
batch (max abs diff <= ``tolerance``, 1e-5) before it is written: a file that fails is refused.
The PID and blend are not in the graph (their state lives in the onboard runtime); their constants
are in the manifest. ``heads=drive`` writes ``<name>_drive.ts`` without the decoders that feed only a
training loss (each kept output equal to the full artifact's) and ``optimize=`` freezes / folds / converts
to channels_last (:mod:`.drive`); the manifest's ``heads`` section says which. The files are logged to the training run in MLflow when the checkpoint names one.

Sources: a training checkpoint (``.ckpt`` with the ``seqdeepipc`` section, see :mod:`seqdeepipc.nets.bundle`)
or a net file (``nets.checkpoints.save_net`` format, e.g. an authors' checkpoint converted with
``python -m seqdeepipc.nets.convert``), whose K, gaps and frame rate come from the ``net_file`` section
of ``conf/export.yaml`` and whose variant is inferred from its switches.

One job per module: :mod:`.source` (reading the checkpoint or net file), :mod:`.manifest` (the manifest
the runtime reads), :mod:`.drive` (the drive head set and the optimisations), :mod:`.parity` (the check
against the eager network), :mod:`.onnx` (the ONNX graph),
:mod:`.writer` (writing the files), :mod:`.publish` (logging them to MLflow) and :mod:`.command` (the
command and its Hydra entry point, run by ``__main__``).
"""

from seqdeepipc.export.command import main, main_from_config, parse_formats
from seqdeepipc.export.drive import (
    HEADS,
    OPTIMIZATIONS,
    DriveNet,
    LeftOut,
    check_optimize,
    drive_net,
    script_for_export,
    training_only,
)
from seqdeepipc.export.manifest import (
    CONTROL_CHANNELS,
    RECORDED_CHANNELS,
    build_manifest,
    control_policy,
    control_section,
    controller_of,
    git_commit,
    output_shapes,
)
from seqdeepipc.export.onnx import ONNX_OPSET, OnnxForward, export_onnx, onnx_missing, onnx_part, run_onnx
from seqdeepipc.export.parity import TOLERANCE, ParityError, check_parity, compare_outputs
from seqdeepipc.export.publish import log_artifacts
from seqdeepipc.export.source import (
    DATA_DEFAULTS,
    PROTOCOL_KEYS,
    SPEC_KEYS,
    Source,
    is_training_checkpoint,
    source_from_checkpoint,
    source_from_config,
    source_from_net_file,
)
from seqdeepipc.export.writer import FORMATS, ExportResult, default_name, export, script_net

__all__ = [
    "CONTROL_CHANNELS", "DATA_DEFAULTS", "FORMATS", "HEADS", "ONNX_OPSET", "OPTIMIZATIONS", "PROTOCOL_KEYS",
    "RECORDED_CHANNELS", "SPEC_KEYS", "TOLERANCE",
    "DriveNet", "ExportResult", "LeftOut", "OnnxForward", "ParityError", "Source",
    "build_manifest", "check_optimize", "check_parity", "compare_outputs", "control_policy", "control_section",
    "controller_of", "default_name", "drive_net", "export", "export_onnx", "git_commit", "is_training_checkpoint", "log_artifacts", "main",
    "main_from_config", "onnx_missing", "onnx_part", "output_shapes", "parse_formats",
    "run_onnx", "script_for_export", "script_net", "source_from_checkpoint", "source_from_config",
    "source_from_net_file", "training_only",
]  # fmt: skip

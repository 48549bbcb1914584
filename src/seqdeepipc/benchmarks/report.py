"""results.md: a summary per model x K, the issue's targets (met / missed, from the records), and one
detail table per benchmark."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from seqdeepipc.benchmarks.common import RECORD_KEYS
from seqdeepipc.benchmarks.models import has_bev
from seqdeepipc.nets import list_models, proposed_model

HIDDEN_COLUMNS = {"root", "threads", "measure"}  # constant per run: stated in the header instead

STREAMING_RATIO = 1.2
LOADER_FACTOR = 3.0
BEV_SHARE_PCT = 5.0
PACKED_FACTOR = 10.0  # packed loader >= 10 x the raw loader (K=3, 2 workers)
PACKED_RATE = 1000.0  # samples/s
CACHE_MB_PER_FRAME = 0.7
DRIVE_RATIO = 0.75  # the drive artifact's K=1 latency <= 0.75 x the full artifact's (the proposed model)


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def to_markdown(records: list[dict[str, Any]]) -> str:
    """One table: the record keys, then every other field present (sorted), one row per record."""
    extra = sorted({k for r in records for k in r} - set(RECORD_KEYS) - HIDDEN_COLUMNS)
    cols = list(RECORD_KEYS) + extra
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in records:
        lines.append("| " + " | ".join(_cell(r.get(c, "")) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def select(records: list[dict[str, Any]], **match: Any) -> list[dict[str, Any]]:
    """Records whose fields equal every ``match`` value (a field a record lacks counts as None)."""
    return [r for r in records if all(r.get(k) == v for k, v in match.items())]


def _one(records: list[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    found = select(records, **match)
    return found[0] if found else None


def is_full_artifact(r: dict[str, Any]) -> bool:
    """A record of the full network as exported by default (records before ``heads`` count as full)."""
    return r.get("heads", "full") == "full" and r.get("optimize", "none") == "none"


def heads_label(r: dict[str, Any]) -> str:
    """``drive``, ``drive+freeze``, ... of a record; ``full`` for the default artifact."""
    heads = str(r.get("heads", "full"))
    optimize = r.get("optimize", "none")
    return heads if optimize in (None, "none") else f"{heads}+{optimize}"


# ----------------------------------------------------------------------------------------------- targets
@dataclass
class TargetCheck:
    """One target on one subject. ``met`` is None when the records needed are missing; ``robust`` says
    whether the verdict also holds when the min/max of the runs are paired the unfavourable way."""

    target: str
    subject: str
    value: float | None
    limit: str
    met: bool | None
    robust: bool
    numbers: str

    @property
    def status(self) -> str:
        if self.met is None:
            return "not measured"
        word = "met" if self.met else "missed"
        return word if self.robust else f"{word} (within noise)"


def _ratio_check(target, subject, num, den, limit, *, at_most, unit="x", scale=1.0, numbers=""):
    """Check ``scale * num / den`` against ``limit`` (``at_most``: <=, else >=) on medians and extremes."""
    value = scale * num["median"] / den["median"]
    best = scale * (num["min"] / den["max"] if at_most else num["max"] / den["min"])
    worst = scale * (num["max"] / den["min"] if at_most else num["min"] / den["max"])
    if at_most:
        met = value <= limit
        robust = worst <= limit if met else best > limit
    else:
        met = value >= limit
        robust = worst >= limit if met else best < limit
    sign = "<=" if at_most else ">="
    return TargetCheck(target, subject, value, f"{sign} {limit:g}{unit}", met, robust, numbers)


def _missing(target: str, subject: str, limit: str, needs: str) -> TargetCheck:
    return TargetCheck(target, subject, None, limit, None, True, f"needs {needs}")


def _variant_label(r: dict[str, Any]) -> str:
    parts = [r["device"]]
    if r.get("variant") not in (None, "fp32"):
        parts.append(r["variant"])
    return " ".join(parts)


def streaming_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """Streaming K=3 step latency <= 1.2 x the K=1 latency (each BEV net in the records, every fusion,
    mode and variant)."""
    name = "streaming K=3 <= 1.2 x K=1"
    limit = f"<= {STREAMING_RATIO:g}x"
    bev_nets = [m for m in list_models() if has_bev(m)]
    present = [m for m in bev_nets if select(records, model=m)]
    if not present:
        return [_missing(name, " / ".join(bev_nets), limit, "streaming records at K=1 and K=3")]
    checks = []
    for model in present:
        k3s = select(records, what="streaming", model=model, seq=3)
        found = False
        for k3 in k3s:
            match = {key: k3.get(key) for key in ("device", "fusion", "mode", "variant", "heads", "optimize")}
            k1 = _one(records, what="streaming", model=model, seq=1, **match)
            if k1 is None:
                continue
            found = True
            subject = f"{model} {k3.get('fusion')} {k3.get('mode')} {_variant_label(k3)}"
            if not is_full_artifact(k3):
                subject += f" {heads_label(k3)}"
            numbers = f"K=3 {k3['median']:.1f} ms / K=1 {k1['median']:.1f} ms"
            checks.append(_ratio_check(name, subject, k3, k1, STREAMING_RATIO, at_most=True, numbers=numbers))
        if not found:
            checks.append(_missing(name, model, limit, "streaming records at K=1 and K=3"))
    return checks


def torchscript_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """TorchScript latency <= eager latency, full forward and streaming."""
    name = "TorchScript <= eager"
    checks = []
    records = [r for r in records if is_full_artifact(r)]  # the other artifacts: drive_targets
    for ts in select(records, what="torchscript"):
        match = {key: ts.get(key) for key in ("model", "seq", "device", "variant")}
        eager = _one(records, what="eager", **match)
        if eager is not None:
            subject = f"{ts['model']} K={ts['seq']} forward {_variant_label(ts)}"
            numbers = f"TorchScript {ts['median']:.1f} ms / eager {eager['median']:.1f} ms"
            checks.append(_ratio_check(name, subject, ts, eager, 1.0, at_most=True, numbers=numbers))
    for ts in select(records, what="streaming", mode="torchscript"):
        match = {key: ts.get(key) for key in ("model", "seq", "device", "variant", "fusion")}
        eager = _one(records, what="streaming", mode="eager", **match)
        if eager is not None:
            fusion = f" {ts['fusion']}" if ts.get("fusion") else ""
            subject = f"{ts['model']} K={ts['seq']} streaming{fusion} {_variant_label(ts)}"
            numbers = f"TorchScript {ts['median']:.1f} ms / eager {eager['median']:.1f} ms"
            checks.append(_ratio_check(name, subject, ts, eager, 1.0, at_most=True, numbers=numbers))
    if not checks:
        checks.append(_missing(name, "-", "<= 1x", "torchscript and eager records"))
    return checks


def loader_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """Loader samples/s with 2 workers >= 3 x the training consumption (samples/s) at the same K."""
    name = "loader (2 workers) >= 3 x training"
    limit = f">= {LOADER_FACTOR:g}x"
    trains = select(records, what="train")
    if not trains or not select(records, what="data", workers=2):
        return [_missing(name, "-", limit, "train records and data records with workers=2")]
    checks = []
    for train in trains:
        data = _one(records, what="data", seq=train["seq"], workers=2, cache="packed") or _one(
            records, what="data", seq=train["seq"], workers=2
        )  # the default loader (packed) when both were measured
        subject = f"{train['model']} K={train['seq']} {_variant_label(train)}"
        if data is None:
            checks.append(_missing(name, subject, limit, f"a data record with K={train['seq']}, workers=2"))
            continue
        numbers = f"loader {data['median']:.1f} / training {train['median']:.2f} samples/s"
        checks.append(_ratio_check(name, subject, data, train, LOADER_FACTOR, at_most=False, numbers=numbers))
    return checks


def _step_ms(train: dict[str, Any]) -> dict[str, Any]:
    """The train record as ms per step (median / min / max) from its samples/s and batch."""
    b = train.get("batch", 5)
    return {
        "median": 1000.0 * b / train["median"],
        "min": 1000.0 * b / train["max"],
        "max": 1000.0 * b / train["min"],
    }


def bev_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """BEV projection of one batch < 5 % of a training step of the proposed model (same K, batch, device)."""
    model = proposed_model()
    name = f"BEV projection < {BEV_SHARE_PCT:g} % of a {model} training step"
    checks = []
    for bev in select(records, what="bev"):
        train = _one(records, what="train", model=model, seq=bev["seq"], device=bev["device"], variant="fp32")
        subject = f"K={bev['seq']} {bev['device']}"
        if train is None:
            checks.append(
                _missing(name, subject, f"< {BEV_SHARE_PCT:g} %", f"a {model} train record at K={bev['seq']}")
            )
            continue
        step = _step_ms(train)
        numbers = f"BEV {bev['median']:.2f} ms / step {step['median']:.0f} ms"
        check = _ratio_check(
            name, subject, bev, step, BEV_SHARE_PCT, at_most=True, unit=" %", scale=100.0, numbers=numbers
        )
        check.limit = f"< {BEV_SHARE_PCT:g} %"
        checks.append(check)
    if not checks:
        checks.append(_missing(name, "-", f"< {BEV_SHARE_PCT:g} %", f"bev and {model} train records"))
    return checks


def packed_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """The packed cache at K=3, 2 workers: >= 10 x the raw loader, >= 1000 samples/s; <= 0.7 MB a frame.
    Only when the data benchmark measured the caches (records with a ``cache`` field)."""
    if not any("cache" in r for r in select(records, what="data")):
        return []
    checks = []
    packed = _one(records, what="data", seq=3, workers=2, cache="packed")
    raw = _one(records, what="data", seq=3, workers=2, cache="none")
    name, subject = "packed loader >= 10 x raw", "K=3, 2 workers"
    if packed is None or raw is None:
        checks.append(_missing(name, subject, f">= {PACKED_FACTOR:g}x", "K=3 data records of both caches"))
    else:
        numbers = f"packed {packed['median']:.0f} / raw {raw['median']:.1f} samples/s"
        checks.append(_ratio_check(name, subject, packed, raw, PACKED_FACTOR, at_most=False, numbers=numbers))
    name, one = f"packed loader >= {PACKED_RATE:g} samples/s", {"median": 1.0, "min": 1.0, "max": 1.0}
    if packed is None:
        checks.append(_missing(name, subject, f">= {PACKED_RATE:g} samples/s", "a K=3 packed data record"))
    else:
        checks.append(
            _ratio_check(name, subject, packed, one, PACKED_RATE, at_most=False, unit=" samples/s",
                         numbers=f"{packed['median']:.0f} samples/s (min {packed['min']:.0f})")
        )  # fmt: skip
    for size in select(records, what="data_cache"):
        checks.append(
            _ratio_check(
                f"packed cache <= {CACHE_MB_PER_FRAME:g} MB a frame", size["size"], size, one,
                CACHE_MB_PER_FRAME, at_most=True, unit=" MB", numbers=f"{size['frames']} frames",
            )
        )  # fmt: skip
    return checks


def drive_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """The proposed model's drive artifact at K = 1: latency <= 0.75 x the full artifact's, from the
    per-round ratios (``ratio_to_full`` records; "within noise" when the rounds' min / max cross the limit).
    Only when the benchmark timed a drive artifact beside the full one (``heads=full,drive``)."""
    model = proposed_model()
    name = f"drive artifact <= {DRIVE_RATIO:g} x full (K=1)"
    one = {"median": 1.0, "min": 1.0, "max": 1.0}
    checks = []
    for r in select(records, what="ratio_to_full", model=model, seq=1, heads="drive"):
        fusion = f" {r['fusion']}" if r.get("fusion") else ""
        subject = f"{model} {r['of']}{fusion} {_variant_label(r)} {heads_label(r)}"
        numbers = (
            f"{heads_label(r)} {r['ms']:.1f} ms / full {r['full_ms']:.1f} ms; "
            f"per-round ratio {r['min']:.2f}..{r['max']:.2f}"
        )
        checks.append(_ratio_check(name, subject, r, one, DRIVE_RATIO, at_most=True, numbers=numbers))
    return checks


def evaluate_targets(records: list[dict[str, Any]]) -> list[TargetCheck]:
    """Every target of the benchmark issue, computed from the records alone."""
    return (
        streaming_targets(records)
        + torchscript_targets(records)
        + loader_targets(records)
        + bev_targets(records)
        + packed_targets(records)
        + drive_targets(records)
    )


def ratios_markdown(records: list[dict[str, Any]]) -> str:
    """One row per ``ratio_to_full`` record: an artifact's latency over the full artifact's, per round."""
    rows = select(records, what="ratio_to_full")
    if not rows:
        return ""
    lines = [
        "| model | K | timed | fusion | device | artifact | full ms | ms | ratio median | min | max | threads |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['seq']} | {r['of']} | {r.get('fusion') or '-'} | {_variant_label(r)} "
            f"| {heads_label(r)} | {r['full_ms']:.1f} | {r['ms']:.1f} | {r['median']:.3f} | {r['min']:.3f} "
            f"| {r['max']:.3f} | {r.get('threads', '-')} |"
        )
    return "\n".join(lines) + "\n"


def targets_markdown(checks: list[TargetCheck]) -> str:
    lines = [
        "| target | subject | measured | limit | status | numbers (medians) |",
        "|---|---|---|---|---|---|",
    ]
    for c in checks:
        value = (
            "-" if c.value is None else (f"{c.value:.2f} %" if c.limit.endswith("%") else f"{c.value:.2f}x")
        )
        if c.value is not None and not c.limit.endswith(("%", "x")):  # an absolute limit: its own unit
            value = f"{c.value:.3g} {c.limit.split(' ', 2)[-1]}"
        lines.append(f"| {c.target} | {c.subject} | {value} | {c.limit} | {c.status} | {c.numbers} |")
    met = sum(c.met is True for c in checks)
    missed = sum(c.met is False for c in checks)
    lines.append("")
    lines.append(
        f'{met} met, {missed} missed, {sum(c.met is None for c in checks)} not measured. "Within noise": the '
        "verdict flips when the runs' min / max are paired the unfavourable way."
    )
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------- summary
SUMMARY_COLUMNS = (
    "params (M)",
    "GFLOP forward",
    "GFLOP streaming",
    "MiB inference",
    "MiB train",
    "eager ms",
    "TorchScript ms",
    "streaming ms (eager / TS)",
    "train samples/s",
    "matmul-peak share %",
)


def _median(r: dict[str, Any] | None, fmt: str = "{:.1f}") -> str:
    return "-" if r is None else fmt.format(r["median"])


def summary_markdown(records: list[dict[str, Any]]) -> str:
    """One row per device x model x K (fp32, default fusion "ema"): the numbers a user picks a model by
    (the full artifact's; the others are in the ratio table)."""
    records = [r for r in records if is_full_artifact(r)]
    keys = []
    for r in records:
        if r["model"] != "-" and r["seq"] is not None:
            key = (r["device"], r["model"], r["seq"])
            if key not in keys:
                keys.append(key)
    if not keys:
        return ""
    lines = [
        "| device | model | K | " + " | ".join(SUMMARY_COLUMNS) + " |",
        "|" + "---|" * (3 + len(SUMMARY_COLUMNS)),
    ]
    for device, model, k in keys:
        at = {"device": device, "model": model}
        fusion = "ema" if has_bev(model) else None
        params = _one(records, what="params", **at)
        stream = {
            mode: _one(records, what="streaming", seq=k, mode=mode, fusion=fusion, variant="fp32", **at)
            for mode in ("eager", "torchscript")
        }
        cells = [
            "-" if params is None else f"{params['median'] / 1e6:.2f}",
            _median(_one(records, what="gflops", step="forward", seq=k, **at), "{:.2f}"),
            _median(_one(records, what="gflops", step="streaming", seq=k, fusion=fusion, **at), "{:.2f}"),
            _median(_one(records, what="memory", phase="inference", seq=k, **at), "{:.0f}"),
            _median(_one(records, what="memory", phase="train", seq=k, variant="fp32", **at), "{:.0f}"),
            _median(_one(records, what="eager", seq=k, variant="fp32", **at)),
            _median(_one(records, what="torchscript", seq=k, variant="fp32", **at)),
            f"{_median(stream['eager'])} / {_median(stream['torchscript'])}",
            _median(_one(records, what="train", seq=k, variant="fp32", **at), "{:.2f}"),
            _median(_one(records, what="train_share", seq=k, variant="fp32", **at), "{:.1f}"),
        ]
        lines.append(f"| {device} | {model} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render(records: list[dict[str, Any]], header: list[str]) -> str:
    """The whole results.md: header lines, summary, targets, then one table per benchmark."""
    parts = ["# seqdeepipc benchmarks", "", *header, ""]
    summary = summary_markdown(records)
    if summary:
        parts += ["## Summary (medians; fp32; BEV nets with temporal_fusion=ema)", "", summary]
    parts += ["## Targets", "", targets_markdown(evaluate_targets(records))]
    ratios = ratios_markdown(records)
    if ratios:
        parts += [
            "## Artifacts against the full one (latency / full's, per interleaved round)",
            "",
            "Each round times every artifact once, one after the other; the ratio is taken within the round. "
            "drive = export heads=drive (no training-only decoders); +freeze / +fold / +channels_last = export "
            "optimize=.",
            "",
            ratios,
        ]
    parts += ["## Details", ""]
    whats = []
    for r in records:
        if r["what"] not in whats:
            whats.append(r["what"])
    for what in whats:
        parts += [f"### {what}", "", to_markdown(select(records, what=what))]
    return "\n".join(parts)

"""Which checkpoint and policy an episode used, by sha256, and whether they are the shipped ones.

- :func:`agent_digests`: the ``checkpoint_sha256`` / ``policy_sha256`` of a built agent (the
  runner writes them into each ``results.csv`` row).
- :func:`shipped_checkpoint` / :func:`shipped_policy`: where the shipped files are
  (``scate_model/checkpoints/<vehicle>/<model>.pt``,
  ``scate_model/policies/<policy>/<vehicle>/policy.zip``), found from the package path, so that
  nothing here imports torch or ``scate_model``.
- :func:`audit_digests`: per (vehicle, method), the digests its rows name, the shipped file's,
  and a status: ``current``, ``stale`` (another file than the shipped one), ``unknown`` (rows
  without a digest, e.g. a ``results.csv`` written before the digest columns) or ``mixed``
  (rows of one method made with different files).
"""

from __future__ import annotations

import importlib.util
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from scate_gym.provenance import sha256_file

__all__ = [
    "POLICY_FILE",
    "DigestAudit",
    "MethodDigests",
    "agent_digests",
    "audit_digests",
    "file_digest",
    "scate_model_dir",
    "shipped_checkpoint",
    "shipped_checkpoints",
    "shipped_policies",
    "shipped_policy",
]

POLICY_FILE = "policy.zip"
_LAST_CHECKPOINT = Path("checkpoints") / "last.zip"
STATUSES = ("current", "stale", "unknown", "mixed")


def scate_model_dir() -> Path | None:
    """The folder of the installed ``scate_model`` package (without importing it), or ``None``
    where it is not installed."""
    spec = importlib.util.find_spec("scate_model")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def shipped_checkpoint(vehicle: str, model: str) -> Path | None:
    """``scate_model/checkpoints/<vehicle>/<model>.pt`` (``model``: ``scate``, ``svdd``,
    ``soft_svdd``, ``nnpu``), or ``None`` without ``scate_model``. The file may not exist."""
    root = scate_model_dir()
    return None if root is None else root / "checkpoints" / vehicle / f"{model}.pt"


def shipped_policy(policy: str, vehicle: str) -> Path | None:
    """``scate_model/policies/<policy>/<vehicle>/policy.zip``, or ``None`` without
    ``scate_model``. The file may not exist."""
    root = scate_model_dir()
    return None if root is None else root / "policies" / policy / vehicle / POLICY_FILE


def shipped_checkpoints(vehicle: str) -> dict[str, Path]:
    """Every shipped checkpoint of ``vehicle`` that exists, by model name."""
    root = scate_model_dir()
    folder = None if root is None else root / "checkpoints" / vehicle
    if folder is None or not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.pt"))}


def shipped_policies(vehicle: str) -> dict[str, Path]:
    """Every shipped ``policy.zip`` of ``vehicle`` that exists, by policy name."""
    root = scate_model_dir()
    folder = None if root is None else root / "policies"
    if folder is None or not folder.is_dir():
        return {}
    return {p.parent.parent.name: p for p in sorted(folder.glob(f"*/{vehicle}/{POLICY_FILE}"))}


@lru_cache(maxsize=256)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    return sha256_file(path)


def file_digest(path: str | Path | None) -> str:
    """Hex sha256 of the file at ``path``; ``""`` for ``None`` or a missing file. Cached by
    path, size and modification time (the report asks for the same shipped files often)."""
    if path is None:
        return ""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return ""
    if not p.is_file():
        return ""
    return _digest(str(p.resolve()), st.st_size, st.st_mtime_ns)


def _policy_model_file(folder: Path) -> Path | None:
    for candidate in (folder / POLICY_FILE, folder / _LAST_CHECKPOINT):
        if candidate.is_file():
            return candidate
    return None


def agent_digests(agent: Any, fallback: Mapping[str, Any] | None = None) -> dict[str, str]:
    """``{"checkpoint_sha256": ..., "policy_sha256": ...}`` of the files ``agent`` read.

    The checkpoint is the agent's ``checkpoint`` attribute (a path: ``SMPPIAgent``), else that
    of its BEV encoder's extra-channel hook (``agent.encoder.extra_channels.checkpoint``: the
    ScaTE cost channels of ``rl_ppo_scate``). The policy is the agent's ``policy_dir`` (a
    policy folder: ``RLAgent``): its ``policy.zip``, else ``checkpoints/last.zip``. Where the
    agent names neither, ``fallback`` (``{"checkpoint": path, "policy": path}``, e.g. the
    shipped files of a registered method) gives them. A digest is ``""`` where there is no
    such file.
    """
    checkpoint = getattr(agent, "checkpoint", None)
    if checkpoint is None:
        hook = getattr(getattr(agent, "encoder", None), "extra_channels", None)
        checkpoint = getattr(hook, "checkpoint", None)
    policy_dir = getattr(agent, "policy_dir", None)
    policy = _policy_model_file(Path(policy_dir)) if policy_dir is not None else None
    if fallback:
        if checkpoint is None:
            checkpoint = fallback.get("checkpoint")
        if policy is None and policy_dir is None:
            policy = fallback.get("policy")
    return {"checkpoint_sha256": file_digest(checkpoint), "policy_sha256": file_digest(policy)}


def _registered(name: str, record: Mapping[str, Any] | None) -> Any:
    """The registry's :class:`~scate_gym.methods.MethodSpec` of ``name`` when the suite's
    record of it is the registered method (the same agent class and kwargs; the class's module
    path may differ, as in a record from before a module moved), else ``None``."""
    from scate_gym.methods import METHODS

    spec = METHODS.get(name)
    if spec is None:
        return None
    if record is not None:
        agent = str(record.get("agent", ""))
        if agent.rpartition(":")[2] != spec.agent.rpartition(":")[2]:
            return None
        if dict(record.get("kwargs", {})) != dict(spec.kwargs):
            return None
    return spec


def expected_files(
    method: str, vehicle: str, record: Mapping[str, Any] | None = None
) -> dict[str, Path | None]:
    """The shipped files the registered ``method`` reads on ``vehicle``:
    ``{"checkpoint_sha256": path or None, "policy_sha256": path or None}`` (both ``None`` for
    a method of a suite's own ``[agents]`` table, or one whose ``record`` differs from the
    registry's)."""
    spec = _registered(method, record)
    out: dict[str, Path | None] = {"checkpoint_sha256": None, "policy_sha256": None}
    if spec is None:
        return out
    if spec.checkpoint:
        out["checkpoint_sha256"] = shipped_checkpoint(vehicle, spec.checkpoint)
    if spec.policy:
        out["policy_sha256"] = shipped_policy(spec.policy, vehicle)
    return out


@dataclass
class MethodDigests:
    """What the rows of one (vehicle, method) say about the files they were made with."""

    vehicle: str
    method: str
    rows: int = 0
    digests: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per digest column, ``{digest: row count}`` (``""``: rows without one)."""
    shipped: dict[str, str] = field(default_factory=dict)
    """Per digest column the method is expected to have, the shipped file's digest (``""``:
    the shipped file is missing)."""
    stale_rows: int = 0
    """Rows naming a digest other than the shipped file's (or a file that does not ship)."""
    unknown_rows: int = 0
    """Rows without the digest the method is expected to have."""

    @property
    def mixed(self) -> bool:
        """Rows of this method name different files (two or more digests in one column)."""
        return any(len([d for d in c if d]) > 1 for c in self.digests.values())

    @property
    def status(self) -> str:
        """``mixed``, ``stale``, ``unknown`` or ``current`` (the first that applies)."""
        if self.mixed:
            return "mixed"
        if self.stale_rows:
            return "stale"
        if self.unknown_rows:
            return "unknown"
        return "current"

    @property
    def mark(self) -> str:
        """The table mark: ``""`` (current), ``"stale"``, ``"digest unknown"``, ``"mixed
        digests"``."""
        return {"current": "", "stale": "stale", "unknown": "digest unknown"}.get(
            self.status, "mixed digests"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "status": self.status,
            "digests": {k: dict(v) for k, v in self.digests.items()},
            "shipped": dict(self.shipped),
            "stale_rows": self.stale_rows,
            "unknown_rows": self.unknown_rows,
        }


@dataclass
class DigestAudit:
    """The digests of a results folder's rows against the shipped files
    (:func:`audit_digests`)."""

    methods: dict[tuple[str, str], MethodDigests]
    """Per (vehicle, method)."""
    row_status: dict[str, str]
    """Per row key: ``current``, ``stale`` or ``unknown`` (rows of methods that read no
    shipped file: ``current``)."""

    def mark(self, vehicle: str, method: str) -> str:
        """The table mark of (vehicle, method) (see :attr:`MethodDigests.mark`)."""
        m = self.methods.get((vehicle, method))
        return "" if m is None else m.mark

    @property
    def mixed(self) -> list[MethodDigests]:
        return [m for m in self.methods.values() if m.mixed]

    def messages(self) -> list[str]:
        """One line per (vehicle, method) whose rows are mixed, stale or of unknown digest."""
        out = []
        for m in self.methods.values():
            if m.status == "current":
                continue
            named = {
                col: ", ".join(f"{d[:12] or '(none)'} x{n}" for d, n in counts.items())
                for col, counts in m.digests.items()
            }
            files = "; ".join(f"{col} {text}" for col, text in named.items() if text)
            shipped = "; ".join(f"{col} {d[:12] or '(missing)'}" for col, d in m.shipped.items())
            what = {
                "mixed": f"rows made with different files ({files})",
                "stale": (
                    f"{m.stale_rows} of {m.rows} rows made with a file other than the shipped "
                    f"one ({files}; shipped: {shipped or 'none'})"
                ),
                "unknown": f"{m.unknown_rows} of {m.rows} rows name no digest (digest unknown)",
            }[m.status]
            out.append(f"{m.method} on {m.vehicle}: {what}")
        return out


def audit_digests(
    rows: Iterable[Mapping[str, str]], methods: Mapping[str, Mapping[str, Any]] | None = None
) -> DigestAudit:
    """Compare the digests of ``rows`` (``results.csv`` rows) with the shipped files.

    ``methods`` is the suite's method records (``suite.json``'s ``suite.methods``: name ->
    agent, kwargs, description). A registered method (the suite's record equal to the
    registry's) is expected to name the shipped checkpoint or policy of its
    :class:`~scate_gym.methods.MethodSpec`: a row without that digest is ``unknown``, one with
    another digest ``stale``. A digest a row names that the method is not known to read (the
    ScaTE channels' checkpoint of ``rl_ppo_scate``, a suite's own agent) is ``stale`` unless it
    equals one of the vehicle's shipped files of that kind.
    """
    cols = ("checkpoint_sha256", "policy_sha256")
    shipped_any: dict[tuple[str, str], set[str]] = {}

    def any_shipped(vehicle: str, col: str) -> set[str]:
        if (vehicle, col) not in shipped_any:
            files = shipped_checkpoints(vehicle) if col == cols[0] else shipped_policies(vehicle)
            shipped_any[(vehicle, col)] = {file_digest(p) for p in files.values()}
        return shipped_any[(vehicle, col)]

    groups: dict[tuple[str, str], MethodDigests] = {}
    counts: dict[tuple[str, str], dict[str, dict[str, int]]] = {}
    row_status: dict[str, str] = {}
    for r in rows:
        key = (r["vehicle"], r["method"])
        if key not in groups:
            record = None if methods is None else methods.get(r["method"])
            expected = expected_files(r["method"], r["vehicle"], record)
            groups[key] = MethodDigests(
                r["vehicle"],
                r["method"],
                shipped={c: file_digest(p) for c, p in expected.items() if p is not None},
            )
            counts[key] = {c: defaultdict(int) for c in cols}
        g = groups[key]
        g.rows += 1
        status = "current"
        for col in cols:
            digest = r.get(col) or ""
            if col in g.shipped:
                counts[key][col][digest] += 1
                if not digest:
                    status = "unknown" if status == "current" else status
                elif digest != g.shipped[col]:
                    status = "stale"
            elif digest:
                counts[key][col][digest] += 1
                if digest not in any_shipped(r["vehicle"], col):
                    status = "stale"
        if r["outcome"] == "error" and status == "unknown":
            status = "current"  # an agent that did not build read no file
        g.stale_rows += status == "stale"
        g.unknown_rows += status == "unknown"
        row_status[r["key"]] = status
    for key, g in groups.items():
        g.digests = {c: dict(v) for c, v in counts[key].items() if v}
    return DigestAudit(groups, row_status)

"""What this process may use of the machine: CPUs and memory, as a farm's container or batch
job limits them (cgroups, v2 or v1), not only what the machine has.

A render-farm job or a container usually sees every CPU and all the memory of its host in
``os.cpu_count()`` and ``/proc/meminfo``, while its cgroup holds it to a CPU quota and a
memory limit; ``lw bake --workers auto`` sized by the host would start a process per host CPU
and be throttled, or killed for memory. Limits of the process's cgroup and of every cgroup
above it count (the smallest wins); where none can be read, the machine's figures stand.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

__all__ = ["usable_cpus", "available_memory", "cgroup_cpu_limit", "cgroup_memory_left"]

_UNLIMITED = 2**60        # cgroup v1 writes "no limit" as a page-rounded 2**63 - 1


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity), at most its cgroups' CPU quota
    rounded up (a quota of 1.5 CPUs runs two processes), at least one."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:                           # not Linux
        cpus = os.cpu_count() or 1
    quota = cgroup_cpu_limit()
    if quota is not None:
        cpus = min(cpus, math.ceil(quota))
    return max(1, cpus)


def available_memory() -> int | None:
    """Bytes of memory this process can still take without swapping or being killed: the
    machine's ``MemAvailable`` (Linux; else its free physical pages), at most what its cgroups'
    memory limits leave; None where neither can be told."""
    have = _meminfo_available()
    left = cgroup_memory_left()
    if have is None:
        return left
    return have if left is None else min(have, left)


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def cgroup_cpu_limit(root: str | os.PathLike = "/sys/fs/cgroup",
                     proc: str | os.PathLike = "/proc/self/cgroup") -> float | None:
    """The CPU quota of this process's cgroups in CPUs (``cpu.max`` of cgroup v2,
    ``cpu.cfs_quota_us / cpu.cfs_period_us`` of v1), the smallest along the hierarchy; None
    when there is none (or no cgroup file system)."""
    return _smallest(_cpu_quota(f) for f in _cgroup_folders(root, proc, "cpu"))


def cgroup_memory_left(root: str | os.PathLike = "/sys/fs/cgroup",
                       proc: str | os.PathLike = "/proc/self/cgroup") -> int | None:
    """Bytes this process's cgroups let it take still: the smallest ``limit - usage`` along
    the hierarchy (``memory.max`` / ``memory.current`` of cgroup v2,
    ``memory.limit_in_bytes`` / ``memory.usage_in_bytes`` of v1); None when nothing limits it."""
    return _smallest(_memory_left(f) for f in _cgroup_folders(root, proc, "memory"))


def _smallest(values):
    """The smallest of ``values`` that are not None (the tightest limit), or None."""
    found = [v for v in values if v is not None]
    return min(found) if found else None


def _cgroup_folders(root, proc, controller: str) -> list[Path]:
    """The folders of this process's cgroup for ``controller`` and of every cgroup above it,
    innermost first: the v1 hierarchy of the controller where there is one, else the unified
    (v2) one."""
    root = Path(root)
    try:
        lines = Path(proc).read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    v1, v2 = None, None
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, names, path = parts
        if names == "" and v2 is None:
            v2 = (root if (root / "cgroup.controllers").exists() else root / "unified", path)
        elif controller in names.split(","):
            v1 = (root / names, path)                # e.g. /sys/fs/cgroup/cpu,cpuacct
    base, path = v1 if v1 is not None else (v2 if v2 is not None else (None, None))
    if base is None:
        return []
    if v1 is not None and not base.is_dir():         # mounted under one controller's name
        alt = root / controller
        base = alt if alt.is_dir() else base
    rel = Path(path.lstrip("/"))
    folders = []
    while True:
        folder = base / rel
        if folder.is_dir():
            folders.append(folder)
        if rel == Path("."):
            return folders
        rel = rel.parent


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None


def _cpu_quota(folder: Path) -> float | None:
    text = _read(folder / "cpu.max")                 # v2: "max 100000" or "150000 100000"
    if text is not None:
        fields = text.split()
        if len(fields) == 2 and fields[0] != "max":
            try:
                quota, period = int(fields[0]), int(fields[1])
            except ValueError:
                return None
            return quota / period if quota > 0 and period > 0 else None
        return None
    quota, period = _read(folder / "cpu.cfs_quota_us"), _read(folder / "cpu.cfs_period_us")
    try:                                             # v1: -1 is no quota
        q, p = int(quota), int(period)
    except (TypeError, ValueError):
        return None
    return q / p if q > 0 and p > 0 else None


def _memory_left(folder: Path) -> int | None:
    for limit_name, usage_name, cache in (
            ("memory.max", "memory.current", "inactive_file"),                    # v2
            ("memory.limit_in_bytes", "memory.usage_in_bytes", "total_inactive_file")):  # v1
        limit = _read(folder / limit_name)
        if limit is None:
            continue
        try:
            cap = int(limit)
        except ValueError:                           # "max"
            return None
        if cap >= _UNLIMITED:
            return None
        try:
            used = int(_read(folder / usage_name) or 0)
        except ValueError:
            used = 0
        # the usage counts the page cache, whose inactive part the kernel takes back before
        # it kills anything (the "working set" of container tools)
        return max(0, cap - max(0, used - _stat(folder, cache)))
    return None


def _stat(folder: Path, key: str) -> int:
    """A counter of a cgroup's ``memory.stat`` (v1's ``total_`` ones count the cgroups below
    it, as its usage does), 0 where unknown."""
    for line in (_read(folder / "memory.stat") or "").splitlines():
        name, _, value = line.partition(" ")
        if name == key:
            try:
                return int(value)
            except ValueError:
                return 0
    return 0

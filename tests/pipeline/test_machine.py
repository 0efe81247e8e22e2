"""``pipeline.machine``: the CPUs and memory a farm's container or batch job leaves a bake
(cgroup v2 and v1 limits, on fake cgroup trees), and how ``--workers`` uses them."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline import bake, machine

GB = 2**30


def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def _limits(tmp_path: Path, proc: str, files: dict[str, str]):
    root = _tree(tmp_path / "cgroup", files)
    (tmp_path / "proc").write_text(proc)
    return (machine.cgroup_cpu_limit(root, tmp_path / "proc"),
            machine.cgroup_memory_left(root, tmp_path / "proc"))


def test_a_v2_container_quota_and_limit_net_of_the_inactive_page_cache(tmp_path):
    """A container (its own cgroup namespace: the process sits at ``/``) with 1.5 CPUs and
    2 GB, 1 GB used of which 0.5 GB is page cache the kernel can take back."""
    cpus, left = _limits(tmp_path, "0::/\n", {
        "cgroup.controllers": "cpu memory\n", "cpu.max": "150000 100000\n",
        "memory.max": f"{2 * GB}\n", "memory.current": f"{GB}\n",
        "memory.stat": f"anon 1234\ninactive_file {GB // 2}\nactive_file 99\n"})
    assert cpus == 1.5 and left == 2 * GB - GB // 2


def test_v2_limits_of_the_cgroups_above_count_the_smallest_wins(tmp_path):
    cpus, left = _limits(tmp_path, "0::/farm/job7\n", {
        "cgroup.controllers": "cpu memory\n",
        "farm/cpu.max": "400000 100000\n", "farm/memory.max": f"{GB}\n",
        "farm/memory.current": f"{GB // 4}\n",
        "farm/job7/cpu.max": "200000 100000\n", "farm/job7/memory.max": "max\n",
        "farm/job7/memory.current": "5\n"})
    assert cpus == 2.0 and left == GB - GB // 4
    cpus, left = _limits(tmp_path / "none", "0::/farm/job7\n", {
        "cgroup.controllers": "cpu memory\n", "farm/job7/cpu.max": "max 100000\n",
        "farm/job7/memory.max": "max\n"})
    assert cpus is None and left is None                 # nothing limits it


def test_v1_hierarchies_with_unlimited_values_and_a_container_without_namespace(tmp_path):
    cpus, left = _limits(tmp_path, "4:memory:/a/b\n2:cpu,cpuacct:/a\n0::/\n", {
        "cpu,cpuacct/a/cpu.cfs_quota_us": "300000\n", "cpu,cpuacct/a/cpu.cfs_period_us": "100000\n",
        "memory/a/b/memory.limit_in_bytes": "9223372036854771712\n",     # v1's "no limit"
        "memory/a/memory.limit_in_bytes": f"{3 * GB}\n",
        "memory/a/memory.usage_in_bytes": f"{2 * GB}\n",
        "memory/a/memory.stat": f"inactive_file 7\ntotal_inactive_file {GB}\n"})
    assert cpus == 3.0 and left == 2 * GB
    # an older container: its cgroup files are mounted at the root, its path names the host's
    cpus, left = _limits(tmp_path / "docker", "5:memory:/docker/abc\n3:cpu:/docker/abc\n", {
        "memory/memory.limit_in_bytes": f"{GB}\n", "memory/memory.usage_in_bytes": "0\n",
        "cpu/cpu.cfs_quota_us": "-1\n", "cpu/cpu.cfs_period_us": "100000\n"})
    assert cpus is None and left == GB


def test_no_cgroups_leaves_the_machines_figures(tmp_path, monkeypatch):
    assert machine.cgroup_cpu_limit(tmp_path, tmp_path / "missing") is None
    assert machine.cgroup_memory_left(tmp_path, tmp_path / "missing") is None
    monkeypatch.setattr(machine, "cgroup_memory_left", lambda: None)
    monkeypatch.setattr(machine, "_meminfo_available", lambda: 5 * GB)
    assert machine.available_memory() == 5 * GB
    monkeypatch.setattr(machine, "cgroup_memory_left", lambda: GB)
    assert machine.available_memory() == GB
    monkeypatch.setattr(machine, "_meminfo_available", lambda: None)
    assert machine.available_memory() == GB


def test_usable_cpus_rounds_a_quota_up_and_never_says_zero(monkeypatch):
    affinity = len(machine.os.sched_getaffinity(0)) if hasattr(machine.os, "sched_getaffinity") \
        else machine.os.cpu_count()
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: 0.5)
    assert machine.usable_cpus() == 1
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: None)
    assert machine.usable_cpus() == affinity
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: 1000.5)
    assert machine.usable_cpus() == affinity


def test_workers_auto_starts_no_more_processes_than_the_memory_left_holds():
    per = bake.AUTO_BYTES_PER_PROCESS
    auto = bake.AutoWorkers(8)
    process = bake.process_bytes(120, 442_000)
    assert bake.PROCESS_BASE_BYTES < process < bake.PROCESS_BASE_BYTES + 120 * 442_000 * 2
    assert bake.pool_size(auto, 20, 9 * per, process, None) == 8        # memory unknown
    assert bake.pool_size(auto, 20, 9 * per, process, 3 * process + 1) == 3
    assert bake.pool_size(auto, 20, 9 * per, process, process // 2) == 1   # always one
    assert bake.pool_size(6, 20, 9 * per, process, process) == 6        # a number is kept


@pytest.mark.parametrize("workers, warned", [("4", True), ("auto", False)])
def test_more_processes_than_the_memory_left_holds_are_said(workers, warned, monkeypatch,
                                                           capsys):
    per_frame = 10 * bake.AUTO_BYTES_PER_PROCESS // 2400      # pays for ten processes
    monkeypatch.setattr(machine, "available_memory",
                        lambda: 2 * bake.process_bytes(120, per_frame) + 1)  # holds two
    args = bake._parser().parse_args(["h.usda", "-o", "s.usd", "--workers", workers])
    args.workers = bake.AutoWorkers(4) if workers == "auto" else args.workers
    n = bake._pool_size(args, 20, 2400, per_frame, warn=True)
    err = capsys.readouterr().err
    assert n == (4 if warned else 2)
    assert ("lw bake: warning: 4 processes may take up to about" in err) == warned, err


def test_the_benchmarks_say_what_machine_they_measured(monkeypatch):
    """``bench/_common.machine_info`` (in every ``bench/bake.py`` result): the usable CPUs,
    the CPU's model and the free page reporting delay, None where there is none."""
    import sys

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2] / "bench"))
    monkeypatch.delitem(sys.modules, "_common", raising=False)
    from _common import machine_info

    info = machine_info()
    assert set(info) == {"cpus", "cpu_model", "page_reporting_delay_ms"}
    assert info["cpus"] == machine.usable_cpus()
    assert info["cpu_model"] is None or isinstance(info["cpu_model"], str)
    delay = info["page_reporting_delay_ms"]
    assert delay is None or (isinstance(delay, int) and delay >= 0)

"""``ocirl reproduce`` spread over a Ray cluster: each stage of the study (demonstrations,
trainings, evaluations) becomes a Ray task once the stages it waits for are done.

    .venv/bin/python -m ocirl.reproduce --ray [ADDRESS] [--study towns|carracing] [--profile quick|full] [--config F]
        [--set KEY=VALUE ...] [--out DIR] [--resume]

Without an ADDRESS (and without ``RAY_ADDRESS``) it starts a local cluster of its own on this
machine (``ray.init("local")``, never one a ``ray start`` left running). Each task runs ``ocirl reproduce --stage ID`` on whichever node Ray places it (one
CPU each: every training and evaluation computes on one thread); the last step, on this
machine, is ``ocirl reproduce --resume``, which finds every stage recorded and writes Table 1,
the figures and the report, exactly as a one-machine run does.

**Where outputs live: a shared filesystem.** ``--out`` must be a folder every node sees at the
same path (NFS or the like), and every node needs the ``ocirl`` binary at the path given by
``--ocirl`` (default: this checkout's ``target/debug/ocirl``, else ``ocirl`` on PATH). Stage
outputs are folders of files written atomically by the Rust stages (a dataset, a run directory
with checkpoints, an evaluation report); moving them through Ray's object store would mean a
second, Python-side copy of that file handling for no gain on a cluster that has a shared
filesystem, which research clusters do.

**Determinism across machines.** Before it schedules anything the driver runs ``ocirl doctor``
on every node and compares the determinism fingerprints (the simulator's trajectory, libtorch's
probe, bit for bit) with this machine's: equal everywhere, the table is the one-machine run's
byte for byte; a node that differs (another CPU's libm or SIMD paths, another build) is named,
and ``--strict-determinism`` refuses to run on it.

A failed stage is retried once (a crashed worker or a failing command alike), then the study
stops with the stage's log (``DIR/logs/ID.log``); finished stages are kept, and ``--resume``
continues the study (on Ray or with ``ocirl reproduce --resume``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

# Test hook: a stage id whose first attempt kills its worker process (to test the retry).
KILL_ONCE_ENV = "OCIRL_REPRODUCE_KILL_ONCE"


def default_binary() -> str:
    """This checkout's debug build of ``ocirl`` when the package is installed from it (the
    test command's editable install), else ``ocirl`` on PATH."""
    here = Path(__file__).resolve()
    if len(here.parents) > 4:
        candidate = here.parents[4] / "target" / "debug" / "ocirl"
        if candidate.is_file():
            return str(candidate)
    return "ocirl"


def log_name(stage_id: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else f"%{ord(c):02X}" for c in stage_id) + ".log"


def _die_with_parent() -> None:
    """In the ``ocirl`` child, before exec: SIGTERM when the Ray worker dies (Linux's
    PR_SET_PDEATHSIG), so a killed worker leaves no stage running unseen (the stage lock would
    refuse its retry while it does)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass  # not Linux: the stage lock still keeps a retry from running beside an orphan


def run_stage(binary: str, out: str, profile_args: list[str], stage_id: str, kill_once: str):
    """One stage, as a Ray task: ``ocirl reproduce --stage ID``; its log goes to
    ``DIR/logs/ID.log``. Raises on failure (Ray retries it once)."""
    logs = Path(out) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    if kill_once == stage_id:
        marker = logs / (log_name(stage_id) + ".killed")
        if not marker.exists():
            marker.write_text("killed once by the test hook\n")
            os._exit(1)  # the worker dies: Ray's system-failure retry
    started = time.perf_counter()
    proc = subprocess.run(
        [binary, "reproduce", "--stage", stage_id, "--out", out, "--quiet", *profile_args],
        capture_output=True,
        text=True,
        preexec_fn=_die_with_parent,
    )
    log = logs / log_name(stage_id)
    tmp = log.with_suffix(".log.tmp")
    tmp.write_text(f"$ ocirl reproduce --stage {stage_id}\n{proc.stdout}{proc.stderr}")
    os.replace(tmp, log)
    if proc.returncode != 0:
        raise RuntimeError(f"stage `{stage_id}` failed (exit {proc.returncode}); log {log}:\n{proc.stderr[-2000:]}")
    return stage_id, proc.stdout.strip(), time.perf_counter() - started


def fingerprints(binary: str) -> dict:
    """This machine's determinism fingerprints (``ocirl doctor --json``): the simulator's
    trajectory and libtorch's probe, bit for bit."""
    report = json.loads(ocirl(binary, ["doctor", "--json"]).stdout)
    return {k: report[k] for k in ("sim_fingerprint", "torch_fingerprint")}


def check_nodes(ray, binary: str, strict: bool) -> None:
    """Runs ``ocirl doctor`` on every node of the cluster and compares its fingerprints with this
    machine's: a node that differs (another CPU's libm or SIMD paths, another build) makes
    results that are not bit-identical to a one-machine run here."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    mine = fingerprints(binary)
    probe = ray.remote(num_cpus=0)(fingerprints)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = {
        n["NodeManagerAddress"]: probe.options(
            scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
        ).remote(binary)
        for n in nodes
    }
    differ = [addr for addr, ref in refs.items() if ray.get(ref) != mine]
    print(f"{len(nodes)} node(s); determinism fingerprints {mine['sim_fingerprint']} / "
          f"{mine['torch_fingerprint']}: {'all equal' if not differ else 'differ on ' + ', '.join(differ)}",
          file=sys.stderr)
    if differ and strict:
        sys.exit("nodes with other fingerprints would make results that differ from a one-machine "
                 "run; run without --strict-determinism to accept that")


def ocirl(binary: str, args: list[str]) -> subprocess.CompletedProcess:
    proc = subprocess.run([binary, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"ocirl {' '.join(args[:2])} failed:\n{proc.stderr.strip()}")
    return proc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ocirl.reproduce", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ray", nargs="?", const="", metavar="ADDRESS", required=True,
                   help="run on Ray: the cluster at ADDRESS, else at RAY_ADDRESS, else a local one")
    p.add_argument("--study", default="towns", choices=["towns", "carracing"],
                   help="which of the paper's experiments (as ocirl reproduce --study)")
    p.add_argument("--profile", default="quick")
    p.add_argument("--config", help="a profile TOML file (as ocirl reproduce --config)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default="reproduce-out")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--ocirl", default=default_binary(), help="the ocirl binary (same path on every node)")
    p.add_argument("--num-cpus", type=int, help="CPUs of a local cluster (default: all)")
    p.add_argument("--retries", type=int, default=1, help="retries of a failed stage (default 1)")
    p.add_argument("--strict-determinism", action="store_true",
                   help="refuse a cluster whose nodes' determinism fingerprints differ from this machine's")
    args = p.parse_args(argv)

    import ray

    out = str(Path(args.out).resolve())
    profile_args = ["--study", args.study, "--profile", args.profile]
    if args.config:
        profile_args += ["--config", str(Path(args.config).resolve())]
    for kv in args.set:
        profile_args += ["--set", kv]
    plan = json.loads(ocirl(args.ocirl, ["reproduce", "--plan-only", "--json", "--out", out, *profile_args]).stdout)
    already = [s for s in plan if s["done"]]
    if (already or (Path(out) / "state.json").exists()) and not args.resume:
        sys.exit(f"{out} already holds a reproduction ({len(already)} stages done): pass --resume "
                 "to continue it, or choose another --out")

    address = args.ray or os.environ.get("RAY_ADDRESS") or None
    # "local": a new cluster of this process, never one a `ray start` left on this machine.
    ray.init(address=address or "local", num_cpus=None if address else args.num_cpus,
             include_dashboard=False, log_to_driver=False)
    check_nodes(ray, args.ocirl, args.strict_determinism)
    task = ray.remote(max_retries=args.retries, retry_exceptions=True)(run_stage)
    kill_once = os.environ.get(KILL_ONCE_ENV, "")
    done = {s["id"] for s in already}
    pending = [s for s in plan if s["id"] not in done]
    running: dict = {}
    total = len(plan)
    start = time.perf_counter()
    print(f"{total} stages, {len(done)} done; Ray: {ray.cluster_resources().get('CPU', 0):.0f} CPUs", file=sys.stderr)
    try:
        while pending or running:
            for s in [s for s in pending if all(d in done for d in s["after"])]:
                pending.remove(s)
                ref = task.options(num_cpus=s["cpus"], name=s["id"]).remote(
                    args.ocirl, out, profile_args, s["id"], kill_once)
                running[ref] = s["id"]
            if not running:
                sys.exit("internal: stages wait for stages that never run")
            ready, _ = ray.wait(list(running), num_returns=1)
            stage_id = running.pop(ready[0])
            try:
                _, line, wall = ray.get(ready[0])
            except Exception as e:  # the retry failed too: stop the study
                # Not forced: the task gets KeyboardInterrupt, and subprocess.run kills and
                # reaps its `ocirl` child (a forced kill would orphan it, still writing).
                for ref in running:
                    ray.cancel(ref, force=False)
                print(f"stage `{stage_id}` failed after {args.retries} retr{'y' if args.retries == 1 else 'ies'}: {e}",
                      file=sys.stderr)
                print(f"finished stages are kept: rerun with --resume --out {out}", file=sys.stderr)
                return 1
            done.add(stage_id)
            print(f"[{len(done)}/{total}] {line} ({wall:.1f} s, {time.perf_counter() - start:.0f} s elapsed)",
                  file=sys.stderr, flush=True)
    finally:
        ray.shutdown()
    final = ocirl(args.ocirl, ["reproduce", "--resume", "--quiet", "--out", out, *profile_args])
    print(final.stdout, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A two-node Ray cluster on this machine, with token authentication, running a tiny Figure 5
(docs/running.md, "Two nodes"): the head and a worker started with ``ray start``, as on two
machines; the experiment's driver connects with ``--address``; its results are compared with the
process pool's, file by file, bit for bit (all but the wall-time columns); its manifest must
name the backend and 2 nodes; a driver without the cluster's token must be refused. The cluster
is stopped at the end (each ``ray start --block`` by the id of the process this script started,
then its process group).

    PYTHONPATH=. /work/shared/tools/heavy .venv/bin/python bench/ray_two_nodes.py

Exit 0 when everything agrees; the numbers are printed as one JSON line."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
TINY = ["--schedule", "learning_short.yaml", "--no-progress", "--seed", "3", "--runs", "2",
        "--max-payload", "0.5", "--conditions", "standard"]
STOP_GRACE_S = 30.0
# what differs between two runs of the same experiment: how long it took (fig5's summary columns
# and its results' keys); everything else must be equal byte for byte
TIMING_COLUMNS = ("wall_s", "trials_per_s")
TIMING_KEYS = ("wall_time", "trials_per_second")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ray_env(token_file: Path, temp: Path) -> dict[str, str]:
    """The environment of every Ray process here: token mode, the cluster's token, this
    package importable (a real cluster installs it on every node)."""
    env = dict(os.environ, RAY_AUTH_MODE="token", RAY_AUTH_TOKEN_PATH=str(token_file),
               RAY_USAGE_STATS_ENABLED="0", PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    env.pop("RAY_AUTH_TOKEN", None)
    env.pop("RAY_ADDRESS", None)
    return env


def start_node(argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen([str(BIN / "ray"), "start", "--block", *argv], env=env,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def stop_node(p: subprocess.Popen[bytes]) -> int | None:
    """SIGTERM to the ``ray start --block`` this script started (it shuts its node down), then
    SIGKILL to its process group if anything of it is left."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(p.pid, signal.SIGKILL)       # the group this script created for it
    except ProcessLookupError:
        pass
    if p.poll() is None:
        p.wait(10)
    return p.returncode


def left_over(marks: tuple[str, ...]) -> list[int]:
    """Processes still naming this cluster's temp folder or its head's address (none, after a
    clean stop)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().decode(errors="replace")
                if any(m in cmd for m in marks):
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def wait_for_nodes(address: str, env: dict[str, str], n: int, within: float) -> int:
    probe = ("import ray,sys,time\n"
             f"ray.init(address={address!r}, log_to_driver=False)\n"
             f"t = time.monotonic() + {within}\n"
             "while True:\n"
             "    k = sum(1 for x in ray.nodes() if x['Alive'])\n"
             f"    if k >= {n} or time.monotonic() > t: print(k); break\n"
             "    time.sleep(0.5)\n")
    r = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                       timeout=within + 120)
    return int(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 and r.stdout.strip() else -1


def refused_without_token(address: str, env: dict[str, str], temp: Path) -> str:
    wrong = temp / "wrong_token"
    wrong.write_text("0" * 32)
    bad = dict(env, RAY_AUTH_TOKEN_PATH=str(wrong))
    r = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address={address!r}); "
                        "print(sum(1 for x in ray.nodes() if x['Alive']))"],
                       env=bad, capture_output=True, text=True, timeout=180)
    tail = (r.stderr.strip().splitlines() or [""])[-1]
    if r.returncode == 0:
        return "ADMITTED: " + r.stdout.strip()
    # the same connection with the cluster's token succeeds (wait_for_nodes): the token is what
    # differs; say whether Ray's own words name it
    named = any(w in r.stderr.lower() for w in ("unauthenticated", "authentication", "token"))
    return f"refused ({'names the token' if named else 'no word of the token'}): {tail[:200]}"


def without_timing(table: Path) -> list[list[str]]:
    import csv
    with open(table, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in rows]


def untimed(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: untimed(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [untimed(v) for v in obj]
    return obj


def fig5(out: Path, extra: list[str], env: dict[str, str]) -> float:
    t0 = time.monotonic()
    r = subprocess.run([str(BIN / "weightlift"), "experiment", "fig5", "--out", str(out), *TINY,
                        *extra], env=env, capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise SystemExit(f"fig5 {' '.join(extra)}: exit {r.returncode}\n{r.stderr[-3000:]}")
    return time.monotonic() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args()
    # short: Ray's socket paths below it must stay under the 107 characters of a unix socket
    temp = Path(tempfile.mkdtemp(prefix="wlray_", dir="/tmp"))
    token = temp / "auth_token"
    gen = subprocess.run([str(BIN / "ray"), "get-auth-token", "--generate"], capture_output=True,
                         text=True, env=dict(os.environ, HOME=str(temp)), timeout=120)
    assert gen.returncode == 0, gen.stderr
    (temp / ".ray" / "auth_token").rename(token)
    env = ray_env(token, temp)
    port = free_port()
    address = f"127.0.0.1:{port}"
    local = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--disable-usage-stats"]
    nodes = []
    report: dict[str, object] = {"address": address}
    try:
        nodes.append(start_node(["--head", "--port", str(port), "--include-dashboard=false",
                                 "--temp-dir", str(temp / "r"), *local], env, temp / "head.log"))
        t0 = time.monotonic()
        assert wait_for_nodes(address, env, 1, 120) == 1, (temp / "head.log").read_text()[-3000:]
        nodes.append(start_node(["--address", address, *local], env, temp / "worker.log"))
        alive = wait_for_nodes(address, env, 2, 120)
        report["nodes_alive"] = alive
        report["cluster_up_s"] = round(time.monotonic() - t0, 1)
        assert alive == 2, (temp / "worker.log").read_text()[-3000:]
        report["wrong_token"] = refused_without_token(address, env, temp)
        report["fig5_ray_s"] = round(fig5(temp / "ray", ["--backend", "ray", "--address", address],
                                          env), 1)
        report["fig5_pool_s"] = round(fig5(temp / "pool", ["--workers", "2"], env), 1)
        manifest = json.loads((temp / "ray" / "fig5.json").read_text())
        report["manifest"] = {k: manifest.get(k) for k in ("backend", "address", "nodes",
                                                            "cluster_cpus")}
        pool_manifest = json.loads((temp / "pool" / "fig5.json").read_text())
        report["pool_manifest"] = {k: pool_manifest.get(k) for k in ("backend", "nodes")}
        tables = sorted(p.name for p in (temp / "pool").glob("*.csv"))
        report["tables_equal"] = {n: without_timing(temp / "pool" / n) ==
                                  without_timing(temp / "ray" / n) for n in tables}
        report["results_equal"] = untimed(manifest["results"]) == untimed(pool_manifest["results"])
    finally:
        report["stopped"] = [stop_node(p) for p in reversed(nodes)]
        time.sleep(1.0)
        report["left_over_processes"] = left_over((str(temp), address))
        if not args.keep:
            subprocess.run(["rm", "-rf", str(temp)], check=False)
        else:
            report["temp"] = str(temp)
    print(json.dumps(report))
    tables_ok = report.get("tables_equal")
    ok = (report.get("nodes_alive") == 2 and str(report.get("wrong_token", "")).startswith("refused")
          and report.get("results_equal") is True and isinstance(tables_ok, dict)
          and bool(tables_ok) and all(tables_ok.values())
          and report.get("manifest") == {"backend": "ray", "address": address, "nodes": 2,
                                         "cluster_cpus": 2}
          and not report["left_over_processes"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

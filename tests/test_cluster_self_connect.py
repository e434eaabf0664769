"""A coordinator reconnecting to a worker port in the ephemeral range must not join itself.

On this host, with nothing listening yet at a worker's port P in the ephemeral range, the
kernel may give the coordinator's reconnecting socket P as its own port; TCP's
simultaneous open then joins the socket to itself, which holds P and leaves the worker
unable to bind it. The test makes that happen at once: in a network namespace of its own
(``unshare -n``), the ephemeral range is narrowed to P alone. Skipped, with the reason,
where a namespace cannot be made.
"""
import json
import shutil
import subprocess
import sys
import textwrap

import pytest

PORT = 40000

SCENARIO = textwrap.dedent(f"""
    import json, sys, threading, time

    from swarmcap import TrackerConfig, default_body
    from swarmcap.lab.model_scenes import corner_cameras
    from swarmcap.net.cluster_config import ClusterConfig
    from swarmcap.net.coordinator import Coordinator, probe
    from swarmcap.net.local import start_worker, stop_worker

    RANGE = "/proc/sys/net/ipv4/ip_local_port_range"
    P = {PORT}
    MODE = sys.argv[1]
    config = TrackerConfig(swarms=1, algorithm="rapso", particles=20, iterations=2, scale=1.0, seed=2)
    cluster = ClusterConfig(heartbeat_s=0.2, timeout_s=2.0, connect_timeout_s=60.0, setup_timeout_s=60.0)
    open(RANGE, "w").write(f"{{P}} {{P}}")          # the only ephemeral port: the worker's
    made = {{}}

    def coordinate():
        try:
            if MODE == "probe":
                made["probe"] = probe([f"tcp://127.0.0.1:{{P}}"], timeout_s=60)
            else:
                made["c"] = Coordinator([f"tcp://127.0.0.1:{{P}}"], corner_cameras(160, 90), default_body(), config,
                                        cluster)
        except Exception as exc:
            made["error"] = repr(exc)

    thread = threading.Thread(target=coordinate, daemon=True)
    thread.start()
    time.sleep(2.0)                                 # reconnecting to P, from P
    open(RANGE, "w").write(f"{{P + 1}} {{P + 2000}}")
    time.sleep(1.5)                                 # a reconnect from another port is due
    out = {{}}
    try:
        worker = start_worker(threads=1, bind=f"tcp://127.0.0.1:{{P}}", timeout=60)
    except RuntimeError as exc:
        out["worker"] = str(exc)[-500:]
    else:
        out["worker"] = "up"
        thread.join(60)
        c = made.get("c")
        out["error"] = made.get("error")
        out["probe"] = made.get("probe")
        if c is not None:
            out["states"] = c.states()
            out["self_connects"] = c.summary()["self_connects"]
            c.close()
        stop_worker(worker)
    print("RESULT " + json.dumps(out), flush=True)
""")


def _unshare_unavailable() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs util-linux's unshare and iproute2's ip"
    probe = subprocess.run(["unshare", "-n", "sh", "-c",
                            "ip link set lo up && cat /proc/sys/net/ipv4/ip_local_port_range"],
                           capture_output=True, text=True, timeout=10)
    if probe.returncode != 0:
        return f"`unshare -n` failed: {probe.stderr.strip()[:200]}"
    return None


def _scenario(tmp_path, mode: str) -> dict:
    reason = _unshare_unavailable()
    if reason is not None:
        pytest.skip(f"no network namespace: {reason}")
    script = tmp_path / "scenario.py"
    script.write_text(SCENARIO)
    run = subprocess.run(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {sys.executable} {script} {mode}"],
                         capture_output=True, text=True, timeout=240)
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, f"the scenario printed no result (rc {run.returncode}): {run.stderr[-3000:]}"
    out = json.loads(lines[-1][len("RESULT "):])
    assert out["worker"] == "up", f"the worker could not bind its port: {out['worker']}"
    return out


def test_a_coordinator_never_holds_a_worker_port_by_joining_itself(tmp_path):
    out = _scenario(tmp_path, "coordinator")
    assert out.get("error") is None, out
    assert out["states"] == {f"tcp://127.0.0.1:{PORT}": "ready"}, out
    assert out["self_connects"] >= 1, out


def test_a_probe_never_holds_a_worker_port_by_joining_itself(tmp_path):
    out = _scenario(tmp_path, "probe")
    assert out.get("error") is None, out
    assert out["probe"] == {f"tcp://127.0.0.1:{PORT}": None}, out

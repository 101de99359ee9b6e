"""Issue 24: nobody on the network defeats the robot's safety. `dyret serve` in its own process, real
WebSocket clients (websockets) in this one, over 127.0.0.1: a client that fills the channel table, an
e-stop/re-arm flood while walking, tokens and roles on the upgrade, and the exit status after an e-stop or
a stopped log."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pytestmark = pytest.mark.realtime  # wall-clock loops: one real-time test at a time (tests/conftest.py)

from remote_inproc import usrpwd_config  # noqa: E402
from test_remote_serve import Serve, drive, env, free_port, states, wait_state  # noqa: E402

from dyretkit.remote.wsclient import FoxgloveClient  # noqa: E402

OPERATOR_TOKEN = "op-" + "a1" * 12
VIEWER_TOKEN = "view-" + "b2" * 12


def _serve(tmp_path, *extra, zenoh=False):
    port = free_port()
    s = Serve(tmp_path, "--foxglove-port", str(port), *([] if zenoh else ["--no-zenoh"]), *extra)
    s.port = port
    return s


def test_a_client_filling_the_channel_table_cannot_silence_another_clients_estop(tmp_path):
    """Issue 24, item 1: one client advertising 1000 channels made every later /dyret/estop `unadvertised`
    (five e-stops left the robot walking)."""
    s = _serve(tmp_path)
    hog = FoxgloveClient(f"ws://127.0.0.1:{s.port}")
    c = FoxgloveClient(f"ws://127.0.0.1:{s.port}")
    try:
        c.subscribe("/events")
        assert wait_state(c, "standing"), s.stderr()
        cmd = c.advertise("/cmd_vel")
        drive(c, cmd, 0.15, 2.0)
        assert "walking" in states(c)
        for i in range(1000):
            hog.advertise(f"/hog/{i}", "json", "std_msgs/msg/String")
        hog_estop = [hog.advertise("/dyret/estop", "json", "std_msgs/msg/Empty") for _ in range(6)]
        time.sleep(1.0)
        estop = c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
        drive(c, cmd, 0.15, 0.3)
        c.publish(estop, b"{}")
        assert wait_state(c, "estop", timeout_s=5.0), states(c)
        rc, report = s.stop()
    finally:
        hog.close()
        c.close()
        s.kill()
    assert rc == 1 and report["final_state"] == "estop"  # and the session says so in its exit status
    assert "run ended in estop" in s.stderr()
    rejected = report["remote"]["rejected"]
    # the hog's share: 32 channels of its own, 4 e-stop channels; the rest refused and counted
    assert rejected["too_many_channels"] == 1000 - 32 + len(hog_estop) - 4, rejected
    assert report["remote"]["estops"] == 1 and report["falls"] == 0


def test_an_estop_rearm_flood_while_walking_ends_latched_never_fallen(tmp_path):
    """Issue 24, item 2: e-stop/re-arm pairs at 2 kHz while walking felled the robot in 3 of 7 trials."""
    s = _serve(tmp_path)
    c = FoxgloveClient(f"ws://127.0.0.1:{s.port}")
    try:
        c.subscribe("/events")
        assert wait_state(c, "standing"), s.stderr()
        cmd = c.advertise("/cmd_vel")
        drive(c, cmd, 0.2, 3.0)
        assert states(c)[-1] == "walking"
        estop = c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
        rearm = c.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty")
        t_end = time.monotonic() + 3.0
        pairs = 0
        while time.monotonic() < t_end:
            c.publish(estop, b"{}")
            c.publish(rearm, b"{}")
            pairs += 1
            if pairs % 2 == 0:
                time.sleep(0.001)
        time.sleep(1.0)
        rc, report = s.stop()
    finally:
        c.close()
        s.kill()
    assert pairs > 1000
    assert report["final_state"] == "estop" and report["falls"] == 0 and rc == 1
    assert report["remote"]["rearms"] == 0  # every e-stop restarted the wait: not one re-arm mid-flood
    assert report["remote"]["rejected"]["rearm_unsettled"] >= 1000


def test_listen_beyond_loopback_without_a_token_is_refused_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "dyretkit.cli", "serve", "--listen", "0.0.0.0", "--no-zenoh"],
                         capture_output=True, text=True, env=env(), timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "--token-file" in out.stderr and "Traceback" not in out.stderr


# A client in another process, as a remote one would be: it connects with the token it is given and reports
# what it could do. (The test process itself watches through a second, operator, connection.)
_CLIENT = """
import json, sys, time
from websockets.exceptions import InvalidStatus
from dyretkit.remote.wsclient import FoxgloveClient
url, how, token = sys.argv[1], sys.argv[2], sys.argv[3]
headers = {"Authorization": f"Bearer {token}"} if how == "header" and token else None
if how == "query" and token:
    url += f"/?token={token}"
try:
    c = FoxgloveClient(url, headers=headers)
except InvalidStatus as exc:
    print(json.dumps({"refused": exc.response.status_code}), flush=True)
    sys.exit(0)
c.subscribe("/dyret/state")
cmd = c.advertise("/cmd_vel")
t_end = time.monotonic() + 3.0
while time.monotonic() < t_end:
    c.publish_twist(cmd, 0.15, 0.0)
    time.sleep(0.05)
print(json.dumps({"refused": None, "state_messages": len(c.messages("/dyret/state"))}), flush=True)
c.close()
"""


def _client(url: str, how: str, token: str) -> dict:
    import json

    out = subprocess.run([sys.executable, "-c", _CLIENT, url, how, token], capture_output=True, text=True,
                         env=env(), timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_tokens_and_roles_over_a_real_socket(tmp_path):
    """Issue 24, item 3: with a token file, no token -> no connection (401 on the upgrade); a viewer's token
    watches but cannot command; an operator's (as a header or a ?token= query) drives."""
    tokens = tmp_path / "tokens"
    tokens.write_text(f"operator {OPERATOR_TOKEN}\nviewer {VIEWER_TOKEN}\n")
    os.chmod(tokens, 0o600)
    s = _serve(tmp_path, "--token-file", str(tokens))
    url = f"ws://127.0.0.1:{s.port}"
    watch = FoxgloveClient(url, headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"})
    try:
        assert "(token required)" in s.stderr()
        watch.subscribe("/events")
        assert wait_state(watch, "standing"), s.stderr()
        assert _client(url, "header", "") == {"refused": 401}
        assert _client(url, "header", "not-a-token-of-ours-at-all") == {"refused": 401}
        assert _client(url, "query", "x" * 24) == {"refused": 401}
        viewer = _client(url, "header", VIEWER_TOKEN)
        assert viewer["refused"] is None and viewer["state_messages"] >= 1  # it sees the robot
        time.sleep(0.5)
        assert "starting" not in states(watch)  # ... and cannot move it
        n = len(states(watch))
        operator = _client(url, "query", OPERATOR_TOKEN)
        assert operator["refused"] is None
        assert "walking" in states(watch)[n:]
        # a local process that bypasses the front (the SDK server's private loopback port) is nobody
        rc, report = s.stop()
    finally:
        watch.close()
        s.kill()
    assert rc == 0, s.stderr()
    rejected = report["remote"]["rejected"]
    assert rejected["unauthorized"] == 3 and rejected["forbidden"] >= 1, rejected
    assert sum(ln.startswith("dyret serve: refused (unauthorized)") for ln in s.stderr().splitlines()) == 3


def test_a_client_bypassing_the_front_cannot_command(tmp_path):
    """The SDK server behind the front listens on a private loopback port: a local process that finds it
    has no session hello, so the gate treats it as nobody."""
    import re

    tokens = tmp_path / "tokens"
    tokens.write_text(f"operator {OPERATOR_TOKEN}\n")
    os.chmod(tokens, 0o600)
    s = _serve(tmp_path, "--token-file", str(tokens))
    watch = FoxgloveClient(f"ws://127.0.0.1:{s.port}", headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"})
    try:
        watch.subscribe("/events")
        assert wait_state(watch, "standing"), s.stderr()
        listening = subprocess.run(["ss", "-ltnp"], capture_output=True, text=True).stdout
        ports = {int(p) for p in re.findall(rf"127\.0\.0\.1:(\d+)\s.*pid={s.proc.pid},", listening)} - {s.port}
        if not ports:
            pytest.skip("ss shows no process ids here")
        sneak = FoxgloveClient(f"ws://127.0.0.1:{min(ports)}")
        try:
            cmd = sneak.advertise("/cmd_vel")
            estop = sneak.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
            drive(sneak, cmd, 0.15, 1.0)
            sneak.publish(estop, b"{}")
            time.sleep(0.5)
        finally:
            sneak.close()
        assert "starting" not in states(watch) and "estop" not in states(watch)
        rc, report = s.stop()
    finally:
        watch.close()
        s.kill()
    assert report["remote"]["rejected"]["unauthenticated"] >= 2


def test_serve_exits_1_when_its_log_stopped(tmp_path):
    """Issue 24, item 5: `dyret serve` exited 0 after its log stopped (a full disk), unlike `dyret run`."""
    log = tmp_path / "log"
    port = free_port()
    cmd = (f"ulimit -f 200; exec '{sys.executable}' -m dyretkit.cli serve --foxglove-port {port} --no-zenoh "
           f"--log '{log}' --json")
    proc = subprocess.Popen(["bash", "-c", cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env())
    try:
        deadline = time.monotonic() + 60
        c = None
        while c is None and time.monotonic() < deadline:
            try:
                c = FoxgloveClient(f"ws://127.0.0.1:{port}")
            except OSError:
                time.sleep(0.2)
        assert c is not None
        c.subscribe("/events")
        assert wait_state(c, "standing")
        cid = c.advertise("/cmd_vel")
        drive(c, cid, 0.1, 6.0)  # ~55 kB of log a second: the 200 kB limit is reached meanwhile
        c.close()
        proc.send_signal(2)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "Traceback" not in err and "dyret: logging stopped" in err


def test_the_hostile_benchmark_short_delivers_every_attack_and_nothing_falls():
    """`dyret bench serve --hostile`, short: every attack reaches the server and is refused (its counters say
    so), the flood ends latched, and the robot does not fall. The latency criteria are the benchmark's, not
    a test's (timing on a shared machine; docs/remote.md has the figures)."""
    pytest.importorskip("zenoh")
    from dyretkit.remote.bench import ATTACKS, FLOOD, bench_hostile

    r = bench_hostile(seconds=4.0, trials=1, latched_estops=3, flood_s=1.5)
    assert set(r["attacks"]) == {*ATTACKS, FLOOD}
    undelivered = {name: a for name, a in r["attacks"].items() if not a["delivered"]}
    assert not undelivered, undelivered
    assert r["falls"] == 0, r["falls_in"]
    assert r["flood"] == {"state_after": "estop", "rearms_during": 0}
    assert r["estop_to_bus_ms"]["n"] == 4 and r["command_to_tick_ms"]["n_walking"] > 10


_ZENOH_ESTOP = """
import os, sys, time
import zenoh
from dyretkit.remote.zenoh_link import session_config
endpoint, config_file = sys.argv[1], sys.argv[2] or None
s = zenoh.open(session_config([], [endpoint], config_file))
time.sleep(1.5)  # the session connects, if the robot lets it
for _ in range(5):
    s.put("dyret/estop", b"")
    time.sleep(0.1)
os._exit(0)
"""


def test_zenoh_user_password_from_the_config_file_keeps_strangers_out(tmp_path):
    """--zenoh-config hands zenoh its own authentication: a peer without the password, or with a wrong one,
    is not let in and its e-stop never arrives; one with it e-stops the robot."""
    pytest.importorskip("zenoh")
    cfg = usrpwd_config(tmp_path / "zenoh.json5", "robot", "robot-secret-robot",
                        {"operator": "zenoh-operator-secret"})
    zport = free_port()
    ep = f"tcp/127.0.0.1:{zport}"
    s = _serve(tmp_path, "--zenoh-listen", ep, "--zenoh-config", cfg, zenoh=True)
    c = FoxgloveClient(f"ws://127.0.0.1:{s.port}")
    try:
        c.subscribe("/events")
        assert wait_state(c, "standing"), s.stderr()
        for stranger in ("", usrpwd_config(tmp_path / "wrong.json5", "operator", "not-the-password")):
            subprocess.run([sys.executable, "-c", _ZENOH_ESTOP, ep, stranger], env=env(), timeout=60)
            assert "estop" not in states(c)
        friend = usrpwd_config(tmp_path / "friend.json5", "operator", "zenoh-operator-secret")
        subprocess.run([sys.executable, "-c", _ZENOH_ESTOP, ep, friend], env=env(), timeout=60)
        assert wait_state(c, "estop", timeout_s=10.0), states(c)
        rc, report = s.stop()
    finally:
        c.close()
        s.kill()
    assert rc == 1 and report["remote"]["estops"] == 5


def test_the_flood_attacker_floods_for_its_seconds_after_it_has_connected():
    """The short benchmark's 1.5 s flood counted from before the attacker's connection: at nice 19 on a
    loaded machine the connection took longer, nothing was sent and the robot walked on (a second flake of
    the test above). A flood of 1 ms still sends its first burst of e-stop/re-arm pairs now."""
    from remote_inproc import robot, until

    from dyretkit.remote.bench import FLOOD, _Attacker
    from dyretkit.remote.foxglove_link import FoxgloveLink

    r = robot()
    link = FoxgloveLink(r.gate, "127.0.0.1", 0)
    flood = _Attacker(FLOOD, f"ws://127.0.0.1:{link.port}", 0.001)
    try:
        flood.ready()
        got = flood.result(60)
        assert got["sent"] >= 20 and got["error"] is None, got
        assert until(lambda: r.gate.estops >= 20), r.gate.counters()
    finally:
        flood.kill()
        link.close()
        r.rt.close()

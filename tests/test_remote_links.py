"""The transports' own failure modes: a port in use or a bad endpoint is a one-line UserError; the endpoint
checks that keep the robot on loopback unless told otherwise."""

from __future__ import annotations

import socket
from types import SimpleNamespace

import pytest
from remote_inproc import usrpwd_config

from dyretkit.errors import UserError
from dyretkit.remote.gate import CommandGate
from dyretkit.remote.zenoh_link import endpoint_host, is_loopback


def test_foxglove_port_in_use_is_a_user_error():
    pytest.importorskip("foxglove")
    from dyretkit.remote.foxglove_link import FoxgloveLink

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(UserError, match=f"--foxglove-port {port}"):
            FoxgloveLink(CommandGate(None, 0.5), "127.0.0.1", port)


def test_zenoh_bad_endpoint_is_a_user_error():
    pytest.importorskip("zenoh")
    from dyretkit.remote.zenoh_link import ZenohLink

    with pytest.raises(UserError, match="zenoh: cannot open"):
        ZenohLink(CommandGate(None, 0.5), ["tcp/127.0.0.1:notaport"], [])


@pytest.mark.parametrize("endpoint, host, loop", [
    ("tcp/127.0.0.1:7447", "127.0.0.1", True), ("tcp/localhost:7447", "localhost", True),
    ("tcp/[::1]:7447", "::1", True), ("udp/0.0.0.0:7447", "0.0.0.0", False),
    ("tcp/192.168.1.5:7447#iface=eth0", "192.168.1.5", False), ("garbage", "", False),
])
def test_endpoint_hosts(endpoint, host, loop):
    assert endpoint_host(endpoint) == host
    assert is_loopback(endpoint_host(endpoint)) is loop


def test_wide_zenoh_listen_needs_the_listen_flag():
    from dyretkit.remote.serve import _check_exposure

    def a(**kw):
        return SimpleNamespace(**{"listen": "127.0.0.1", "zenoh": True, "zenoh_listen": None, "foxglove_port": -1,
                                  "token_file": None, "zenoh_config": None, **kw})

    with pytest.raises(UserError, match="--listen"):
        _check_exposure(a(zenoh_listen=["tcp/0.0.0.0:7448"]))
    _check_exposure(a(zenoh_listen=["tcp/127.0.0.1:7448"]))


def test_a_zenoh_connect_beyond_loopback_needs_credentials():
    """Decision 0032: a session connected to a router elsewhere hears whatever anyone publishes there on the
    command keys, and the zenoh source is an operator; only a listen endpoint was checked."""
    from dyretkit.remote.serve import _check_exposure

    def a(**kw):
        return SimpleNamespace(**{"listen": "127.0.0.1", "zenoh": True, "zenoh_listen": None, "foxglove_port": -1,
                                  "token_file": None, "zenoh_config": None, **kw})

    with pytest.raises(UserError) as exc:
        _check_exposure(a(zenoh_connect=["tcp/192.168.1.5:7447"]))
    assert str(exc.value).startswith("--zenoh-connect tcp/192.168.1.5:7447: beyond loopback whatever publishes "
                                     "there drives the robot; give --zenoh-config FILE")
    for local in ("tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "unixsock-stream//tmp/z.sock"):
        _check_exposure(a(zenoh_connect=[local]))
    _check_exposure(a(zenoh=False, zenoh_connect=["tcp/192.168.1.5:7447"]))  # no zenoh session at all


def test_nothing_listens_beyond_loopback_without_credentials(tmp_path):
    """Issue 24: --listen 0.0.0.0 opened the robot to anyone who could reach the port."""
    pytest.importorskip("zenoh")
    from dyretkit.remote.serve import _check_exposure

    def a(**kw):
        return SimpleNamespace(**{"listen": "0.0.0.0", "zenoh": True, "zenoh_listen": None, "foxglove_port": 8765,
                                  "token_file": None, "zenoh_config": None, **kw})

    with pytest.raises(UserError, match="--token-file") as exc:
        _check_exposure(a())
    assert "\n" not in str(exc.value)
    _check_exposure(a(token_file="tokens"))  # read (and checked) later, by the server
    _check_exposure(a(foxglove_port=-1))  # no Foxglove server: nothing to guard
    with pytest.raises(UserError, match="--zenoh-config"):
        _check_exposure(a(foxglove_port=-1, zenoh_listen=["tcp/0.0.0.0:7448"]))
    open_cfg = tmp_path / "open.json5"
    open_cfg.write_text('{ "mode": "peer" }')
    with pytest.raises(UserError, match="sets none of"):
        _check_exposure(a(foxglove_port=-1, zenoh_listen=["tcp/0.0.0.0:7448"], zenoh_config=str(open_cfg)))
    for body, what in (('{ transport: { auth: { usrpwd: { user: "robot", password: "s3cret-s3cret" } } } }',
                        "user-password"),
                       ('{ access_control: { enabled: true, default_permission: "deny" } }', "access control")):
        cfg = tmp_path / "z.json5"
        cfg.write_text(body)
        from dyretkit.remote.zenoh_link import check_secured

        assert check_secured(str(cfg)) == [what]
        _check_exposure(a(foxglove_port=-1, zenoh_listen=["tcp/0.0.0.0:7448"], zenoh_config=str(cfg)))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ not: [ json5")
    with pytest.raises(UserError, match="not a zenoh config"):
        _check_exposure(a(foxglove_port=-1, zenoh_config=str(bad)))


def test_token_file_format_and_mode(tmp_path):
    from dyretkit.remote.front import load_tokens, presented_token, role_of

    f = tmp_path / "tokens"
    f.write_text("# lab tokens\noperator aaaaaaaaaaaaaaaaaaaa\n\nviewer  bbbbbbbbbbbbbbbbbbbb\n")
    f.chmod(0o644)
    with pytest.raises(UserError, match="chmod 600"):
        load_tokens(str(f))
    f.chmod(0o600)
    creds = load_tokens(str(f))
    assert role_of(creds, "aaaaaaaaaaaaaaaaaaaa") == "operator" and role_of(creds, "bbbbbbbbbbbbbbbbbbbb") == "viewer"
    assert role_of(creds, "aaaaaaaaaaaaaaaaaaab") is None and role_of(creds, None) is None
    for body, words in (("admin aaaaaaaaaaaaaaaaaaaa", "line 1: expected"), ("operator short", "at least 16"),
                        ("operator aaaaaaaaaaaaaaaaaaaa\nviewer aaaaaaaaaaaaaaaaaaaa", "the same token twice"),
                        ("# nothing", "no token"), ("operator a b", "line 1: expected")):
        f.write_text(body)
        with pytest.raises(UserError, match=words) as exc:
            load_tokens(str(f))
        assert "\n" not in str(exc.value)
    with pytest.raises(UserError, match="missing: token file not found"):
        load_tokens(str(tmp_path / "missing"))
    assert presented_token("/", {"Authorization": "Bearer xyz"}) == "xyz"
    assert presented_token("/?token=abc&x=1", {}) == "abc"
    assert presented_token("/?token=abc", {"Authorization": "Basic Zm9v"}) == "abc"
    assert presented_token("/", {"Authorization": "Bearer "}) is None


def test_zenoh_latched_topic_answers_a_late_reader():
    """A zenoh reader that comes after the URDF was published gets it by a `get` on the same key (the
    queryable beside the publisher), as a ROS 2 bridge's transient-local reader would."""
    pytest.importorskip("zenoh")
    import time

    import zenoh

    from dyretkit.remote.zenoh_link import ZenohLink, session_config

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = ZenohLink(CommandGate(None, 0.5), [f"tcp/127.0.0.1:{port}"], [], namespace="r1")
    try:
        publish = link.declare("/robot_description", "std_msgs/msg/String", "string data", latched=True)
        plain = link.declare("/joint_states", "sensor_msgs/msg/JointState", "")
        publish(b"<robot/>", 1)
        plain(b"state", 1)
        reader = zenoh.open(session_config([], [f"tcp/127.0.0.1:{port}"]))
        try:
            got: list[bytes] = []
            deadline = time.monotonic() + 20
            while not got and time.monotonic() < deadline:  # the session connects in the background
                got = [r.ok.payload.to_bytes() for r in reader.get("r1/robot_description", timeout=2.0) if r.ok]
                time.sleep(0.1)
            assert got == [b"<robot/>"]
            assert not [r for r in reader.get("r1/joint_states", timeout=0.5) if r.ok]  # not latched: no answer
        finally:
            reader.close()
    finally:
        link.close()


def _remote_args(**kw):
    from types import SimpleNamespace

    base = {"max_speed": 1.0, "max_turn_rate": 2.0, "foxglove_port": 8765, "namespace": "",
            "zenoh_listen": None, "zenoh_connect": None}
    return SimpleNamespace(**{**base, **kw})


@pytest.mark.parametrize("kw, words", [
    ({"max_speed": float("nan")}, "--max-speed must be a finite number"),  # NaN switched the limit off
    ({"max_speed": -1.0}, "--max-speed must be a finite number"),  # every command rejected
    ({"max_turn_rate": float("inf")}, "--max-turn-rate must be a finite number"),
    ({"max_speed": 1e308}, "--max-speed must be a finite number in (0, 100]"),
    ({"foxglove_port": -2}, "--foxglove-port must be 0-65535, or -1"),
    ({"foxglove_port": 70000}, "--foxglove-port must be 0-65535"),
    ({"namespace": "a?b#"}, "--namespace"),  # crashed zenoh with a traceback
    ({"namespace": "a//b"}, "--namespace"),
    ({"namespace": "**"}, "--namespace"),  # would take every robot's commands
    ({"namespace": "a/$*x"}, "--namespace"),
    ({"zenoh_connect": ["tcp/127.0.0.1:70000"]}, "--zenoh-connect tcp/127.0.0.1:70000: expected"),
    ({"zenoh_connect": ["tcp/127.0.0.1:-1"]}, "--zenoh-connect"),
    ({"zenoh_connect": ["tcp/127.0.0.1:0"]}, "port 1-65535"),
    ({"zenoh_listen": ["garbage"]}, "--zenoh-listen garbage: expected PROTOCOL/ADDRESS"),
])
def test_remote_options_a_server_must_not_start_with_are_refused(kw, words):
    from dyretkit.remote.serve import check_remote_options

    with pytest.raises(UserError) as exc:
        check_remote_options(_remote_args(**kw))
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_remote_options_that_are_fine_pass():
    from dyretkit.remote.serve import check_remote_options

    for kw in ({}, {"foxglove_port": -1}, {"foxglove_port": 0}, {"namespace": "/robot1/"},
               {"namespace": "lab.a/dyret_2"}, {"zenoh_listen": ["tcp/127.0.0.1:0"]},
               {"zenoh_connect": ["tcp/[::1]:7447"]}, {"max_speed": 0.3, "max_turn_rate": 0.5},
               # zenoh's ?metadata and #config parts, and a locator with no port at all
               {"zenoh_connect": ["tcp/127.0.0.1:7447?prio=1-5"]}, {"zenoh_listen": ["tcp/127.0.0.1:7448#iface=lo"]},
               {"zenoh_connect": ["unixsock-stream//tmp/z.sock"]}, {"zenoh_connect": ["udp/127.0.0.1:7447"]}):
        check_remote_options(_remote_args(**kw))


def test_a_sensor_session_beyond_loopback_needs_credentials_before_any_bus_opens(tmp_path, capsys):
    """A sensor session on a router elsewhere hears whoever publishes the IMU or mocap key there: a spoofed
    IMU fakes a fall or hides a real tilt. Before, --sensor-connect took any endpoint without a word."""
    from dyretkit.cli import main

    out = tmp_path / "log"
    for flag, ep in (("--sensor-connect", "tcp/192.168.1.5:7447"), ("--sensor-listen", "tcp/0.0.0.0:7448")):
        rc = main(["run", "--speed", "0", "--duration", "1", "--imu", "zenoh", flag, ep, "--log-dir", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert f"{flag} {ep}: beyond loopback whoever publishes there feeds the estimator" in err
        assert not out.exists()  # refused before the run made anything
    (tmp_path / "open.json5").write_text("{}")
    rc = main(["run", "--speed", "0", "--duration", "1", "--mocap", "lab/pose", "--sensor-connect",
               "tcp/192.168.1.5:7447", "--sensor-config", str(tmp_path / "open.json5"), "--log-dir", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--sensor-config" in err and "sets none of" in err, err
    (tmp_path / "bad.json5").write_text("{{{ not json5")  # zenoh's own refusal names the flag given too
    rc = main(["run", "--speed", "0", "--duration", "1", "--mocap", "lab/pose", "--sensor-connect",
               "tcp/192.168.1.5:7447", "--sensor-config", str(tmp_path / "bad.json5"), "--log-dir", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("dyret: error: --sensor-config ") and "not a zenoh config" in err, err
    from dyretkit.cliargs import check_sensor_exposure

    def a(**kw):
        return SimpleNamespace(**{"imu": "zenoh", "mocap": None, "sensor_connect": None, "sensor_listen": None,
                                  "sensor_config": None, **kw})

    check_sensor_exposure(a(sensor_connect=["tcp/127.0.0.1:7447", "unixsock-stream//tmp/z.sock"]))
    check_sensor_exposure(a(imu=None, sensor_connect=["tcp/192.168.1.5:7447"]))  # no sensor session opens
    check_sensor_exposure(a(imu="none", sensor_connect=["tcp/192.168.1.5:7447"]))
    check_sensor_exposure(a(imu="can", sensor_connect=["tcp/192.168.1.5:7447"]))
    with pytest.raises(UserError, match="--sensor-connect"):
        check_sensor_exposure(a(imu="zenoh:lab/imu", sensor_connect=["tcp/192.168.1.5:7447"]))
    secured = usrpwd_config(tmp_path / "z.json5", "robot", "robot-secret-robot")
    check_sensor_exposure(a(sensor_connect=["tcp/192.168.1.5:7447"], sensor_config=secured))

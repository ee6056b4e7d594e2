"""Opening a worker's (or `cpdrl status`'s) Zenoh session, saying what it waits for.

A client's `zenoh.open` with `connect/timeout_ms` -1 (workers wait for a teacher started later) waits in
silence, even when the endpoint is up but the TLS handshake fails: Zenoh reports no handshake error to the
application. Here the session is opened in a thread while this one says, every WAIT_LOG_S, which endpoints
it waits for and what a probe of each finds (nothing listening; TCP up; TLS: certificate not trusted, with
the CA and certificate of the Zenoh config), and, given a timeout, gives up after it with that finding.
This thread stays in Python's waits, so Ctrl-C ends the wait at once (tests/integration/test_connecting.py).
"""
from __future__ import annotations

import json
import socket
import ssl
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from protocol.zenoh_config import open_session

WAIT_LOG_S = 30.0
PROBE_TIMEOUT_S = 3.0
TLS = "transport/link/tls"


class ConnectTimeout(RuntimeError):
    """No session within the connect timeout; the message says what the endpoints looked like."""


def open_waiting(config: zenoh.Config, endpoints: list[str], timeout_s: float | None,
                 say: Callable[[str], None]) -> zenoh.Session:
    """The opened session; ConnectTimeout after `timeout_s` (None: wait for ever, saying so every WAIT_LOG_S)."""
    if timeout_s is not None:
        if not timeout_s > 0:
            raise ValueError(f"the connect timeout must be positive, not {timeout_s}")
        config.insert_json5("connect/timeout_ms", json.dumps(int(timeout_s * 1000)))
        config.insert_json5("connect/exit_on_failure", "true")
    opened: dict[str, Any] = {}

    def attempt() -> None:
        try:
            opened["session"] = open_session(config)
        except Exception as error:  # noqa: BLE001  (zenoh raises ZError; any failure is reported below)
            opened["error"] = error

    thread = threading.Thread(target=attempt, name="cpdrl-zenoh-open", daemon=True)
    started = time.monotonic()
    thread.start()
    while True:
        waited = time.monotonic() - started
        step = WAIT_LOG_S if timeout_s is None else min(WAIT_LOG_S, timeout_s + PROBE_TIMEOUT_S - waited)
        thread.join(max(step, 0.1))
        if not thread.is_alive():
            break
        waited = time.monotonic() - started
        if timeout_s is not None and waited >= timeout_s + PROBE_TIMEOUT_S:
            break  # Zenoh did not give up by itself: give up here
        say(f"waiting {waited:.0f} s for the teacher at {', '.join(endpoints)}: {diagnose_all(endpoints, config)}")
    if "session" in opened:
        return opened["session"]
    raise ConnectTimeout(f"no connection to {', '.join(endpoints)} within {timeout_s:.0f} s: "
                         f"{diagnose_all(endpoints, config)}")


def diagnose_all(endpoints: list[str], config: zenoh.Config) -> str:
    return "; ".join(f"{endpoint}: {diagnose(endpoint, config)}" for endpoint in endpoints)


def diagnose(endpoint: str, config: zenoh.Config) -> str:
    """What a plain probe of one endpoint finds, in words."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.split("#")[0].rpartition(":")
    host = host.strip("[]")
    if protocol not in ("tcp", "tls") or not port.isdigit():
        return "not probed (only tcp/ and tls/ endpoints are)"
    try:
        sock = socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT_S)
    except ConnectionRefusedError:
        return "nothing listens there (connection refused)"
    except TimeoutError:
        return f"no answer within {PROBE_TIMEOUT_S:.0f} s (the host is down or a firewall drops the packets)"
    except OSError as error:
        return f"cannot reach it ({error.strerror or error})"
    with sock:
        if protocol == "tcp":
            return "TCP connects; waiting for the Zenoh session"
        return _tls_probe(sock, host, config)


def _tls_probe(sock: socket.socket, host: str, config: zenoh.Config) -> str:
    def setting(key: str) -> Any:
        return json.loads(config.get_json(f"{TLS}/{key}"))

    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    try:
        ca = setting("root_ca_certificate")
        context.load_verify_locations(cafile=ca) if ca else context.load_default_certs()
        if setting("connect_certificate") and setting("connect_private_key"):
            context.load_cert_chain(setting("connect_certificate"), setting("connect_private_key"))
    except (OSError, ssl.SSLError) as error:
        return f"TLS: cannot read this side's CA or certificate ({error})"
    context.check_hostname = setting("verify_name_on_connect") is not False
    try:
        with context.wrap_socket(sock, server_hostname=host):
            return "TCP connects and the TLS handshake succeeds; waiting for the Zenoh session"
    except ssl.SSLCertVerificationError as error:
        return f"TLS: certificate not trusted ({error.verify_message})"
    except ssl.SSLError as error:
        return f"TLS: handshake failed ({error.reason or error})"
    except OSError as error:
        return f"TLS: the connection dropped during the handshake ({error})"

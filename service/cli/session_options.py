"""The ``--zenoh-*`` options of the networked commands and the session they open.

A thin layer over :func:`flutterscope.wire.session.open_session`: every way the options can
fail becomes a one-line :class:`~flutterscope.cli.UsageError` naming the option.
"""

from __future__ import annotations

import argparse
import re
from typing import TYPE_CHECKING

from flutterscope.wire.session import DEFAULT_PORT, ROLES, open_session, validate_port

if TYPE_CHECKING:
    import zenoh


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--zenoh-*`` options every networked command shares."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="zenoh JSON5 config file; replaces the loopback defaults entirely",
    )
    group.add_argument(
        "--zenoh-port",
        type=int,
        default=DEFAULT_PORT,
        metavar="PORT",
        help=f"router port on 127.0.0.1 (default {DEFAULT_PORT})",
    )
    group.add_argument(
        "--zenoh-role",
        choices=ROLES,
        default="auto",
        help="auto: router on the port if free, else client of it (default)",
    )


def add_publisher_arguments(parser: argparse.ArgumentParser, wait_default: float = 5.0,
                            on_disconnect: tuple[str, str] = ("wait", "it can pause")) -> None:
    """The ``--zenoh-*`` options plus ``--wait-for-subscriber`` and ``--on-disconnect`` of
    commands that publish a run (:class:`flutterscope.adapters.publisher.RunPublisher`);
    ``on_disconnect``: the command's default and why."""
    add_session_arguments(parser)
    default, why = on_disconnect
    parser.add_argument(
        "--on-disconnect", choices=("wait", "drop"), default=default,
        help="when no subscriber takes the samples any more (a router outage): wait holds the "
        "step until one is back, drop counts it as not delivered and goes on; either way the "
        f"end says which steps reached nobody (default {default}: {why})")
    parser.add_argument(
        "--wait-for-subscriber",
        type=float,
        default=wait_default,
        metavar="S",
        help=f"wait this long for a subscriber before the first sample [s] "
        f"(default {wait_default:g})",
    )


def session_from_arguments(args: argparse.Namespace) -> zenoh.Session:
    """Open the session the ``--zenoh-*`` options of :func:`add_session_arguments` describe.

    Every way the options can fail (a port out of range, a config file that is missing or
    that zenoh rejects, no router to connect to, a port a router cannot listen on) raises
    :class:`flutterscope.cli.UsageError` naming the option, never a traceback. So does a
    ``--wait-for-subscriber`` (:func:`add_publisher_arguments`) that is negative or not
    finite: every command that has it opens its session here, before it publishes.
    """
    import zenoh
    from flutterscope.cli import UsageError

    if hasattr(args, "wait_for_subscriber"):
        checked_wait_for_subscriber(args.wait_for_subscriber)

    if args.zenoh_config is not None:
        try:
            return open_session(args.zenoh_config)
        except FileNotFoundError as error:
            raise UsageError(f"--zenoh-config: {error}") from None
        except zenoh.ZError as error:
            raise UsageError(
                f"--zenoh-config {args.zenoh_config}: zenoh cannot open a session from it: "
                f"{_zenoh_reason(error)}{_tls_hint(args.zenoh_config)}"
            ) from None
    role, port = args.zenoh_role, args.zenoh_port
    try:
        validate_port(port)
    except ValueError:
        raise UsageError(f"--zenoh-port: expected an integer in 1..65535; found {port}") from None
    try:
        return open_session(role=role, port=port)
    except zenoh.ZError as error:
        # zenoh 1.10 raises ZError both for a client that found no router within
        # CONNECT_TIMEOUT_MS ("Unable to connect to any of [...]. Timeout!") and for a
        # router whose listener cannot bind ("Can not create a new TCP listener ...").
        if role == "router":
            message = (f"cannot listen on 127.0.0.1:{port} (--zenoh-role router): "
                       f"{_zenoh_reason(error)}")
        elif role == "auto":
            message = (f"127.0.0.1:{port} is taken, but no zenoh router answers on it "
                       f"(--zenoh-role auto, --zenoh-port {port})")
        else:
            message = f"no zenoh router on 127.0.0.1:{port} (--zenoh-role {role})"
        raise UsageError(message) from None


def checked_wait_for_subscriber(seconds: float) -> float:
    """``--wait-for-subscriber`` [s] when finite and >= 0, or UsageError naming the option."""
    from flutterscope.cli import UsageError
    from flutterscope.validation import validate_number

    try:
        return validate_number(seconds, "--wait-for-subscriber", "[s]", allow_zero=True)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _tls_hint(config_file: str) -> str:
    """What to say besides zenoh's own words when a session from ``config_file`` could not
    be opened on a ``tls/`` (or ``quic/``) endpoint: zenoh only says "Unable to connect ...
    Timeout!", while the router's log says why (UnknownCA, peer sent no certificates)."""
    import json

    import zenoh

    try:
        endpoints = json.loads(zenoh.Config.from_file(str(config_file)).get_json(
            "connect/endpoints"))
    except (zenoh.ZError, ValueError):
        return ""
    if isinstance(endpoints, dict):  # per-mode lists
        endpoints = [e for mode in endpoints.values() for e in (mode or [])]
    secured = [e for e in endpoints or [] if str(e).startswith(("tls/", "quic/"))]
    if not secured:
        return ""
    return (f"; {secured[0]} is a TLS endpoint: TLS may be the reason (a certificate of "
            "another CA, none where the router wants one, or a name that does not match; "
            "the router's log says which, e.g. UnknownCA or 'peer sent no certificates')")


def _zenoh_reason(error: Exception) -> str:
    """A zenoh error's text on one line, without the Rust source locations it carries."""
    return " ".join(re.sub(r" at /\S+\.rs:\d+\.?", "", str(error)).split())


def checked_run_id(text: str | None) -> str | None:
    """``--run-id`` as typed (None: not given), or UsageError when it could not name a
    run's keys."""
    from flutterscope.cli import UsageError
    from flutterscope.wire.keys import validate_run_id

    if text is None:
        return None
    try:
        return validate_run_id(text)
    except ValueError:
        raise UsageError(
            f"--run-id: expected letters, digits, '_', '.', '-'; found {text!r}"
        ) from None

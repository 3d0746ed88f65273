"""The zenoh key space of a distributed run: ``mavsim/<run>/...``."""

from __future__ import annotations

import json
import re

from mavsim.errors import UserError

ENV = "env"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_name(value: str, what: str) -> str:
    """A run id or worker id: 1-64 letters, digits, '_', '.', '-' (one zenoh key chunk)."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise UserError(f"{what}: {value!r} must be 1-64 letters, digits, '_', '.' or '-'")
    return value


def scene_key(run: str, worker: str) -> str:
    """Where ``worker`` asks for the scene (its identity is this key's last chunk)."""
    return f"mavsim/{run}/scene/{worker}"


def scene_pattern(run: str) -> str:
    return f"mavsim/{run}/scene/*"


def answer_aad(key: str) -> str:
    """What the env's answer on a scene key is sealed to (not the question's own key)."""
    return f"{key}#answer"


def last_chunk(key: str) -> str:
    return str(key).rsplit("/", 1)[-1]


def alive_key(run: str, who: str) -> str:
    return f"mavsim/{run}/alive/{who}"


def alive_pattern(run: str) -> str:
    return f"mavsim/{run}/alive/*"


def obs_key(run: str, worker: str) -> str:
    return f"mavsim/{run}/obs/{worker}"


def act_key(run: str, worker: str) -> str:
    return f"mavsim/{run}/act/{worker}"


def act_pattern(run: str) -> str:
    return f"mavsim/{run}/act/*"


def ctl_key(run: str) -> str:
    return f"mavsim/{run}/ctl"


LEASE_MS = 60_000
"""zenoh link lease in ms (zenoh's default is 10 000)."""


def zenoh_config(
    *,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: str | None = None,
):
    """A peer-mode zenoh config, multicast scouting off, from an optional JSON5 file whose
    settings the given endpoints override (TLS, authentication and routers live in the file)."""
    import zenoh

    if config_file is not None:
        try:
            conf = zenoh.Config.from_file(config_file)
        except Exception as exc:
            raise UserError(f"--zenoh-config: cannot read {config_file!r} ({exc})") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        # a link counts as lost only after LEASE_MS without a keep-alive: a worker starved of
        # CPU (a loaded machine) must not look dead; a process that exits or is killed closes
        # its connection and its liveliness token goes at once, whatever the lease
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf

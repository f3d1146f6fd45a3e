"""The command line and the config of a service process (``python -m services.<name>``)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from typing import Any

from common import config as config_mod
from common.config import ServiceConfig


def service_argparser(service: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"python -m services.{service}")
    parser.add_argument("--config", help="TOML config file")
    parser.add_argument("--robot", help="robot id (key namespace tele/{robot})")
    parser.add_argument("--mode", choices=["lockstep", "realtime"], help="timing.mode")
    parser.add_argument("--connect", action="append", help="zenoh endpoint to connect to")
    parser.add_argument("--listen", action="append", help="zenoh endpoint to listen on")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    parser.add_argument("--log-level", default="info")
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config (defaults <- file <- env <- overrides) as TOML, exit",
    )
    return parser


def load_service_config(
    cfg_cls: type[ServiceConfig],
    args: argparse.Namespace,
    env: Mapping[str, str] | None = None,
) -> Any:
    """The config a service process builds from its arguments (and ``env``, default
    os.environ); the launcher calls it too, to validate and record what each service gets."""
    overrides = list(args.set)
    if args.robot:
        overrides.append(f"robot={json.dumps(args.robot)}")
    if args.mode:
        overrides.append(f"timing.mode={json.dumps(args.mode)}")
    if args.connect:
        overrides.append(f"zenoh.connect={json.dumps(args.connect)}")
    if args.listen:
        overrides.append(f"zenoh.listen={json.dumps(args.listen)}")
    return config_mod.load(cfg_cls, args.config, overrides, env=env)

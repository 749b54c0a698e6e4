"""`cadloc serve` and `cadloc keys create`: the HTTP service and its API keys."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cadloc.service.settings import Settings

from .common import UsageError

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _keys_exist(settings: Settings) -> bool:
    from cadloc.service.keys import all_keys
    from cadloc.service.storage import Store

    return bool(all_keys(Store(settings)))


def _keys(args: argparse.Namespace) -> int:
    from cadloc.service.keys import create_key
    from cadloc.service.settings import Settings
    from cadloc.service.storage import Store

    settings = Settings(data_dir=Path(args.data)) if args.data else Settings()
    print(create_key(Store(settings), args.scope))
    print("cadloc: the key is shown once; only its hash is stored", file=sys.stderr)
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from cadloc.service.app import create_app
    from cadloc.service.settings import Settings

    settings = Settings(host=args.host, port=args.port)
    if args.data:
        settings = Settings(host=args.host, port=args.port, data_dir=Path(args.data))
    if not _keys_exist(settings) and settings.host not in LOOPBACK:
        raise UsageError(
            f"refusing to serve on {settings.host} without API keys: create one with "
            "'cadloc keys create --scope write' or set CADLOC_API_KEYS"
        )
    if not _keys_exist(settings):
        print("cadloc: warning: no API keys configured; the service is open to this machine", file=sys.stderr)
    print(
        f"cadloc: serving on http://{settings.host}:{settings.port} (docs at /docs), data in {settings.data_dir}",
        file=sys.stderr,
    )
    app = create_app(settings)
    cranfield = getattr(app.state, "cranfield", None)
    if cranfield is not None:
        print(f"cadloc: preloaded assembly 'cranfield': id {cranfield['id']}", file=sys.stderr, flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    srv = sub.add_parser("serve", help="run the HTTP service (SQLite in --data, Cranfield preloaded)")
    srv.add_argument("--host", default="127.0.0.1")
    srv.add_argument("--port", type=int, default=8000)
    srv.add_argument("--data", help="data directory (default ~/.local/share/cadloc or CADLOC_DATA_DIR)")
    srv.set_defaults(func=_serve)

    keys = sub.add_parser("keys", help="API keys of the service")
    keys_sub = keys.add_subparsers(dest="keys", required=True)
    kc = keys_sub.add_parser("create", help="create a key (printed once, stored as a hash)")
    kc.add_argument("--scope", choices=["read", "write"], required=True)
    kc.add_argument("--data", help="the service's data directory")
    kc.set_defaults(func=_keys)

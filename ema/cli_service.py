"""Sub-commands of ``ema`` for the service: ``serve`` (the backend) and ``keys`` (API keys)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

__all__ = ["register"]


def _settings(args: argparse.Namespace) -> Any:
    from backend.config import Settings

    overrides: dict[str, Any] = {}
    if getattr(args, "db", None):
        overrides["database_url"] = args.db
    for name in ("ssl_certfile", "ssl_keyfile"):
        if getattr(args, name, None):
            overrides[name] = getattr(args, name)
    try:
        return Settings(**overrides)
    except Exception as exc:  # pydantic's ValidationError: say which variable is wrong
        raise SystemExit(f"ema: bad configuration: {exc}") from None


def cmd_serve(args: argparse.Namespace) -> int:
    """Run the backend with uvicorn (migrating the database to the newest schema first)."""
    import uvicorn

    from backend.app import create_app

    settings = _settings(args)
    if args.public_read:
        settings.public_read = True
    where = settings.url.split("@")[-1] if "@" in settings.url else settings.url
    scheme = "https" if settings.ssl_certfile else "http"
    print(f"ema serve: database {where}; API at {scheme}://{args.host}:{args.port}/docs", file=sys.stderr)
    common: dict[str, Any] = {
        "host": args.host,
        "port": args.port,
        "log_level": args.log_level,
        "access_log": args.access_log,
    }
    if settings.ssl_certfile:
        common["ssl_certfile"] = str(settings.ssl_certfile)
        common["ssl_keyfile"] = str(settings.ssl_keyfile)
    elif args.host not in ("127.0.0.1", "localhost", "::1"):
        print(
            "ema serve: plain HTTP on a network address: API keys travel in clear text; terminate TLS "
            "in front (docker-compose.yml's proxy) or give --ssl-certfile/--ssl-keyfile",
            file=sys.stderr,
        )
    if args.workers > 1:
        if settings.url.startswith("sqlite"):
            print(
                "ema serve: --workers needs PostgreSQL (SQLite has one writer; use 1 worker)", file=sys.stderr
            )
            return 2
        # Each worker process builds the app from the environment: pass the command line's choices on.
        os.environ["EMA_DATABASE_URL"] = settings.url
        os.environ["EMA_PUBLIC_READ"] = "1" if settings.public_read else "0"
        if settings.ssl_certfile:
            os.environ["EMA_SSL_CERTFILE"] = str(settings.ssl_certfile)
            os.environ["EMA_SSL_KEYFILE"] = str(settings.ssl_keyfile)
        uvicorn.run("backend.app:create_app", factory=True, workers=args.workers, **common)
        return 0
    uvicorn.run(create_app(settings), **common)
    return 0


def _where(url: str) -> str:
    """A database URL to show: without a password."""
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def missing_database(url: str) -> str | None:
    """Why a command that reads stored data cannot use ``url``: a SQLite file that does not
    exist (a mistyped --db would otherwise be created empty and report nothing), else None."""
    from db.session import sqlite_path

    path = sqlite_path(url)
    if path is None or path.exists():
        return None
    return f"no database at {path}: give --db (or EMA_DATABASE_URL) of the one ema serve uses"


def _key_session(args: argparse.Namespace, *, existing: bool = False) -> Any:
    """The settings and an engine on the database ``ema serve`` would use (migrated to head);
    ``existing``: refuse a SQLite file that does not exist yet (listing or revoking keys)."""
    from db.migrate import upgrade
    from db.session import make_engine

    settings = _settings(args)
    if existing and (why := missing_database(settings.url)):
        raise SystemExit(f"ema keys: {why}")
    engine = make_engine(settings.url)
    try:
        upgrade(engine)
    except Exception as exc:
        engine.dispose()
        raise SystemExit(f"ema keys: cannot reach the database {_where(settings.url)}: {exc}") from None
    return settings, engine


def cmd_keys_create(args: argparse.Namespace) -> int:
    """Create an API key and print it once (only its hash is stored)."""
    from backend.auth import create_key
    from db.session import make_sessionmaker

    settings, engine = _key_session(args)
    try:
        with make_sessionmaker(engine)() as session:
            key = create_key(session, args.role, args.name or "")
            session.commit()
    except Exception as exc:
        print(f"ema keys: cannot reach the database {_where(settings.url)}: {exc}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
    print(key)
    print(f"a {args.role} key; it is shown only now: store it (EMA_API_KEY for the gateway)", file=sys.stderr)
    print(f"ema keys: in the database {_where(settings.url)}", file=sys.stderr)
    return 0


def _when(t: Any) -> str:
    return "-" if t is None else f"{t:%Y-%m-%d %H:%M}Z"


def cmd_keys_list(args: argparse.Namespace) -> int:
    """List the keys: id, name, role, prefix, created, last used, revoked (never a secret)."""
    from backend.auth import list_keys
    from db.session import make_sessionmaker

    settings, engine = _key_session(args, existing=True)
    try:
        with make_sessionmaker(engine)() as session:
            rows = list_keys(session, revoked=args.all)
            table = [
                (str(k.id), k.name, k.role, k.prefix + "...", _when(k.created_at), _when(k.last_used_at),
                 _when(k.revoked_at))
                for k in rows
            ]  # fmt: skip
    finally:
        engine.dispose()
    head = ("ID", "NAME", "ROLE", "PREFIX", "CREATED", "LAST USED", "REVOKED")
    widths = [max(len(r[c]) for r in [head, *table]) for c in range(len(head))]
    for r in [head, *table]:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
    print(f"ema keys: {len(table)} key(s) in the database {_where(settings.url)}", file=sys.stderr)
    return 0


def cmd_keys_revoke(args: argparse.Namespace) -> int:
    """Revoke a key by its id: the server refuses it from its next request on."""
    from backend.audit import audit
    from backend.auth import Principal, revoke_key
    from db.session import make_sessionmaker

    settings, engine = _key_session(args, existing=True)
    try:
        with make_sessionmaker(engine)() as session:
            row = revoke_key(session, args.key_id)
            if row is None:
                print(
                    f"ema keys: no key {args.key_id} in {_where(settings.url)} (ema keys list)",
                    file=sys.stderr,
                )
                return 1
            audit(session, Principal("ema keys (command line)", "admin"), "key.revoke", str(row.id),
                  name=row.name, role=row.role)  # fmt: skip
            session.commit()
            print(f"revoked key {row.id} ({row.name}, {row.role}) in {_where(settings.url)}")
    finally:
        engine.dispose()
    return 0


def register(sub: Any) -> None:
    """Add ``serve`` and ``keys`` to the ``ema`` parser."""
    serve = sub.add_parser(
        "serve",
        help="run the backend (REST API v1 and the dashboard)",
        description="Run the backend. Settings come from EMA_* variables (EMA_DATABASE_URL, "
        "EMA_DATA_DIR, EMA_PUBLIC_READ, ...); the database is created and migrated at start.",
    )
    serve.add_argument(
        "--db", metavar="URL", help="database URL (default: SQLite under EMA_DATA_DIR, ./data)"
    )
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument(
        "--port", type=int, default=int(os.environ.get("EMA_PORT", "8000")), help="default 8000"
    )
    serve.add_argument("--public-read", action="store_true", help="allow reads without a key")
    serve.add_argument(
        "--ssl-certfile", metavar="PEM", help="serve HTTPS with this certificate (EMA_SSL_CERTFILE)"
    )
    serve.add_argument("--ssl-keyfile", metavar="PEM", help="its private key (EMA_SSL_KEYFILE)")
    serve.add_argument(
        "--workers",
        type=int,
        default=1,
        help="server processes (PostgreSQL only; each has its analysis pool)",
    )
    serve.add_argument(
        "--log-level", default="info", choices=("critical", "error", "warning", "info", "debug")
    )
    serve.add_argument("--access-log", action="store_true", help="log every request")
    serve.set_defaults(func=cmd_serve)

    keys = sub.add_parser("keys", help="manage API keys", description="Manage API keys.")
    keys_sub = keys.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    create = keys_sub.add_parser("create", help="create a key and print it once")
    create.add_argument("--role", required=True, choices=("viewer", "maintainer", "gateway", "admin"))
    create.add_argument("--name", help="a name to tell the key apart (e.g. the gateway's host)")
    db_help = "database URL (default: as ema serve: EMA_DATABASE_URL, else SQLite under EMA_DATA_DIR)"
    create.add_argument("--db", metavar="URL", help=db_help)
    create.set_defaults(func=cmd_keys_create)
    listing = keys_sub.add_parser("list", help="list the keys (never their secrets)")
    listing.add_argument("--all", action="store_true", help="include revoked keys")
    listing.add_argument("--db", metavar="URL", help=db_help)
    listing.set_defaults(func=cmd_keys_list)
    revoke = keys_sub.add_parser("revoke", help="revoke a key by its id (see ema keys list)")
    revoke.add_argument("key_id", type=int, metavar="KEY_ID")
    revoke.add_argument("--db", metavar="URL", help=db_help)
    revoke.set_defaults(func=cmd_keys_revoke)

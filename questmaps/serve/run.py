"""Running the viewer: check the bundle(s) and the port first, then hand the app to uvicorn."""

from __future__ import annotations

import ipaddress
import socket
from pathlib import Path

from questmaps.errors import InputError
from questmaps.serve.params import ServeParams


def check_port(host: str, port: int) -> None:
    """InputError when ``host:port`` cannot be bound (in use, or not an address of this machine)."""
    if not 0 < port < 65536:
        raise InputError(f"port {port} is not in 1..65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise InputError(
                f"cannot listen on {host}:{port} ({exc.strerror or exc}); "
                "choose another with --port"
            ) from None


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(
    path: str | Path,
    host: str = "127.0.0.1",
    port: int = 8000,
    *,
    params: ServeParams | None = None,
    console=None,
    runtime: str = "auto",
) -> None:
    """Serve the bundle (or folder of bundles) at ``path`` until interrupted.

    Raises BundleError / InputError before listening when no map can be read or the port is
    taken, so the caller can print one line and exit non-zero. runtime: where the text encoders
    run (``auto`` | ``onnx`` | ``torch``, the config's ``map.runtime``).
    """
    import uvicorn
    from rich.console import Console

    from questmaps.serve.app import create_app

    console = console or Console()
    hosts = ["127.0.0.1", "localhost", "[::1]", "::1"] if is_loopback(host) else None
    with console.status(f"reading {path} ..."):
        app = create_app(path, params=params, allowed_hosts=hosts, runtime=runtime)
    check_port(host, port)
    maps = app.state.catalog
    broken = [e for e in maps.values() if not e.ok]
    for e in broken:
        console.print(f"[yellow]skipped {e.map_id}: {e.error}[/yellow]")
    if not is_loopback(host):
        console.print(
            f"[yellow]listening on {host}: anyone who can reach this machine can read the "
            "map[/yellow]"
        )
    url_host = f"[{host}]" if ":" in host else host
    console.print(
        f"serving {len(maps) - len(broken)} map(s) at http://{url_host}:{port}/ "
        f"(API: http://{url_host}:{port}/docs) - Ctrl+C stops"
    )
    uvicorn.run(app, host=host, port=port, log_level="warning")

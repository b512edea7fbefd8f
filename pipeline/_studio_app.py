"""The studio's web app (:mod:`pipeline._studio`): the guard every request passes, the
routes, and the server."""

from __future__ import annotations

import asyncio
import json
import secrets
import threading
from http.cookies import SimpleCookie
from pathlib import Path
from urllib.parse import parse_qs

from physrig import PhysrigError
from pipeline._studio import MAX_BODY, Studio, StudioConfig

COOKIE = "physrig_studio"


class Guard:
    """ASGI middleware: the token (``?token=`` or the cookie the page gets with it), the app's
    own Host and Origin, and a bounded body; anything else is refused before a route runs."""

    def __init__(self, app, studio: Studio):
        self.app, self.studio = app, studio

    def _allowed(self, scope) -> str | None:
        port = self.studio.port
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        hosts = {f"127.0.0.1:{port}", f"localhost:{port}"}
        if headers.get("host") not in hosts:
            return "this app answers only at its own address (127.0.0.1)"
        origin = headers.get("origin")
        if origin is not None and origin not in {f"http://{h}" for h in hosts}:
            return "a request from another site"
        token = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [""])[0]
        if not token and "cookie" in headers:
            jar = SimpleCookie()
            jar.load(headers["cookie"])
            token = jar[COOKIE].value if COOKIE in jar else ""
        if not secrets.compare_digest(token.encode(), self.studio.token.encode()):
            return "the token is missing or wrong: open the URL physrig studio printed"
        return None

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        problem = self._allowed(scope)
        if problem is not None:
            if scope["type"] == "websocket":
                await receive()
                return await send({"type": "websocket.close", "code": 1008, "reason": problem})
            return await _plain(send, 403, problem)
        if scope["type"] == "websocket":
            return await self.app(scope, receive, send)
        too_large = f"a request body is at most {MAX_BODY >> 20} MB"
        length = dict(scope.get("headers", [])).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
            return await _plain(send, 413, too_large)
        # The body read here, whole and bounded, then handed on (a body in chunks says no length).
        body, more = b"", True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > MAX_BODY:
                return await _plain(send, 413, too_large)
        replayed = False

        async def replay():
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)


async def _plain(send, status: int, text: str):
    body = text.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/plain; charset=utf-8"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


def build_app(studio: Studio):
    """The Starlette app of ``studio``, behind its :class:`Guard`."""
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
    from starlette.routing import Route, WebSocketRoute

    async def index(request):
        html = (studio.page / "index.html").read_text()
        response = HTMLResponse(html)
        response.set_cookie(COOKIE, studio.token, httponly=True, samesite="strict")
        return response

    def served(root: Path, allowed: tuple[str, ...]):
        async def handler(request):
            rel = request.path_params["path"]
            path = (root / rel).resolve()
            if not any(path.is_relative_to((root / a).resolve()) for a in allowed) or not path.is_file():
                return Response("not found", status_code=404)
            return FileResponse(path, media_type="text/javascript" if path.suffix == ".js" else None)
        return handler

    async def character(request):
        return JSONResponse(await asyncio.to_thread(studio.character_json))

    async def body(request):
        try:
            return json.loads(await request.body())
        except (ValueError, UnicodeDecodeError):
            return None

    async def save(request):
        data = await body(request)
        try:
            if not isinstance(data, dict):
                raise PhysrigError("expected {\"name\": ..., \"settings\": {...}}")
            path = await asyncio.to_thread(studio.save, str(data.get("name", "")), data.get("settings"))
        except PhysrigError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        return JSONResponse({"path": str(path), "files": studio.files()})

    async def load(request):
        data = await body(request)
        try:
            settings = await asyncio.to_thread(studio.load, str((data or {}).get("name", "")))
        except PhysrigError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        return JSONResponse({"settings": settings})

    async def socket(ws):
        # Each page stops only its own previews: a newer one it asks for, or its going away.
        await ws.accept()
        loop = asyncio.get_running_loop()
        task, stop = None, threading.Event()
        try:
            while True:
                text = await ws.receive_text()
                if len(text) > MAX_BODY:
                    await ws.send_json({"type": "error", "message": "message too large"})
                    continue
                try:
                    data = json.loads(text)
                except ValueError:
                    await ws.send_json({"type": "error", "message": "not JSON"})
                    continue
                if task is not None:
                    stop.set()  # the running preview stops at its next frame
                    await task
                stop = threading.Event()
                task = asyncio.create_task(_preview(ws, loop, data, stop))
        except Exception:  # the page went away
            stop.set()
            if task is not None:
                await asyncio.gather(task, return_exceptions=True)

    async def _preview(ws, loop, data, stop):
        if not isinstance(data, dict):
            return await ws.send_json({"type": "error", "message": "expected {\"type\": \"preview\", ...}"})
        ident = data.get("id")
        await ws.send_json({"type": "start", "id": ident, "vertices": studio.rig.n_vertices})

        def send_frame(payload: bytes):
            asyncio.run_coroutine_threadsafe(ws.send_bytes(payload), loop).result()

        try:
            frames = await asyncio.to_thread(studio.simulate, data, send_frame, stop)
            done = "cancelled" if stop.is_set() else "done"  # a newer preview took over
            await ws.send_json({"type": done, "id": ident, "frames": frames})
        except PhysrigError as exc:
            await ws.send_json({"type": "error", "id": ident, "message": str(exc)})
        except Exception as exc:  # a fault of ours: said on the page, the app goes on
            await ws.send_json({"type": "error", "id": ident, "message": f"internal error ({type(exc).__name__}: {exc})"})

    async def favicon(request):
        return Response(status_code=204)

    routes = [Route("/", index), Route("/favicon.ico", favicon), Route("/static/{path:path}", served(studio.page, (".",))),
              Route("/three/{path:path}", served(studio.three, ("build", "examples/jsm"))),
              Route("/api/character", character), Route("/api/save", save, methods=["POST"]),
              Route("/api/load", load, methods=["POST"]), WebSocketRoute("/ws", socket)]
    return Guard(Starlette(routes=routes), studio)


def make_server(config: StudioConfig):
    """The studio, its uvicorn server (not yet running), its listening socket and its URL."""
    import socket as socketlib

    import uvicorn

    studio = Studio(config)
    sock = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_STREAM)
    sock.setsockopt(socketlib.SOL_SOCKET, socketlib.SO_REUSEADDR, 1)
    try:
        sock.bind(("127.0.0.1", config.port))
    except OSError as exc:
        sock.close()
        raise PhysrigError(f"cannot listen on 127.0.0.1:{config.port} ({exc.strerror}); choose another --port") from None
    studio.port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(build_app(studio), log_level="warning", ws="websockets-sansio", lifespan="off",
                                            ws_max_size=MAX_BODY))
    return studio, server, sock, f"http://127.0.0.1:{studio.port}/?token={studio.token}"


def serve(config: StudioConfig, ready=None) -> None:
    """Run the studio until interrupted; ``ready(url)`` is called once it listens."""
    studio, server, sock, url = make_server(config)

    def announce():
        while not server.started:
            threading.Event().wait(0.05)
        if ready is not None:
            ready(url)

    threading.Thread(target=announce, daemon=True).start()
    server.run(sockets=[sock])

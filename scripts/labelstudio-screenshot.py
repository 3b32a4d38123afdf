#!/usr/bin/env python3
"""Render the labelling page of one review task in headless Chromium, logged in, as a PNG.

Used to make docs/images/labelstudio_review.png. Chromium's --screenshot mode cannot log in, so a
small local proxy logs in once through Label Studio's login form (Django session) and forwards
every browser request to the server with that session cookie.

  .venv/bin/python scripts/labelstudio-screenshot.py --data-dir DIR --project-title TITLE \
      --out docs/images/labelstudio_review.png

DIR is the data directory scripts/labelstudio-server.sh started the server with (its labelstudio.env
and .admin files give the URL and the admin login).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx

HOP = {"connection", "keep-alive", "transfer-encoding", "content-encoding", "content-length", "host"}


def read_kv(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if "=" in line:
            k, v = line.removeprefix("export ").split("=", 1)
            out[k] = v
    return out


def login(url: str, email: str, password: str) -> httpx.Client:
    client = httpx.Client(base_url=url, follow_redirects=False, timeout=60)
    page = client.get("/user/login/")
    token = re.search(r'name="csrfmiddlewaretoken" value="([^"]+)"', page.text)
    if token is None:
        sys.exit("labelstudio-screenshot: no login form at /user/login/")
    r = client.post(
        "/user/login/",
        data={"csrfmiddlewaretoken": token.group(1), "email": email, "password": password},
        headers={"Referer": url + "/user/login/"},
    )
    if "sessionid" not in client.cookies:
        sys.exit(f"labelstudio-screenshot: login failed (HTTP {r.status_code})")
    return client


def serve_proxy(upstream: httpx.Client) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        def _forward(self) -> None:
            length = int(self.headers.get("Content-Length") or 0)
            body = self.rfile.read(length) if length else None
            headers = {k: v for k, v in self.headers.items() if k.lower() not in HOP | {"cookie"}}
            r = upstream.request(self.command, self.path, content=body, headers=headers)
            self.send_response(r.status_code)
            for k, v in r.headers.items():
                if k.lower() not in HOP | {"set-cookie"}:
                    self.send_header(k, v)
            self.send_header("Content-Length", str(len(r.content)))
            self.end_headers()
            self.wfile.write(r.content)

        do_GET = do_POST = do_PATCH = do_PUT = do_DELETE = _forward

        def log_message(self, *args: object) -> None:
            pass

    srv = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-dir", type=Path, required=True)
    ap.add_argument("--project-title", default="lcvn-bench instruction review")
    ap.add_argument("--segment-id", default=None, help="the sub-scene to show (default: the first task)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--size", default="1500,1400")
    ap.add_argument("--wait-ms", type=int, default=25000)
    args = ap.parse_args()
    env = read_kv(args.data_dir / "labelstudio.env")
    admin = read_kv(args.data_dir / ".admin")
    url = env["LCVN_BENCH_LS_URL"]
    client = login(url, admin["ADMIN"], admin["PASSWORD"])
    projects = client.get("/api/projects", params={"title": args.project_title}).json()
    project = next(p for p in projects["results"] if p["title"] == args.project_title)
    tasks = client.get("/api/tasks", params={"project": project["id"], "page_size": 100}).json()["tasks"]
    task = next(t for t in tasks if args.segment_id in (None, t["data"].get("segment_id")))
    proxy = serve_proxy(client)
    page = f"http://127.0.0.1:{proxy.server_address[1]}/projects/{project['id']}/data?task={task['id']}"
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("labelstudio-screenshot: chromium not found (apt-get install chromium)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--hide-scrollbars", f"--window-size={args.size}",
            f"--virtual-time-budget={args.wait_ms}", f"--screenshot={args.out.resolve()}", page,
        ]  # fmt: skip
        subprocess.run(cmd, check=True, timeout=180, capture_output=True)
    proxy.shutdown()
    print(f"{args.out} (task {task['id']}, {task['data'].get('segment_id')})")


if __name__ == "__main__":
    main()

"""Serve the teacher's page (``flexmlfd gui``) and read it once over HTTP and its WebSocket: the page's
web stack (starlette, uvicorn's websockets-sansio, websockets) at whatever versions are installed.
Run by tests/floors/check_floors.sh in the floors venv; exit 0 if the page and one state came back."""

import json
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main() -> int:
    out = Path(tempfile.mkdtemp(prefix="flexmlfd-smoke-"))
    gui = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleet.cli",
            "gui",
            "beacon_homing",
            "--out",
            str(out),
            "--port",
            "0",
            "--stay",
            "--zenoh-listen",
            "tcp/127.0.0.1:0",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url_file = out / "gui-main.url"
        deadline = time.monotonic() + 60
        while not url_file.exists() and gui.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if not url_file.exists():
            gui.kill()
            print("page_smoke: the GUI did not come up:\n" + gui.stderr.read()[-2000:], file=sys.stderr)
            return 1
        url = url_file.read_text().strip()
        time.sleep(0.5)  # the URL file is written just before uvicorn serves
        try:
            page = urllib.request.urlopen(url, timeout=10).read().decode()
        except OSError as exc:
            gui.terminate()
            print(f"page_smoke: {url}: {exc}; the GUI said:\n" + gui.stderr.read()[-1500:], file=sys.stderr)
            return 1
        assert "flexmlfd-token" in page, "the page has no token"
        from websockets.sync.client import connect

        with connect(url.replace("http", "ws") + "ws", open_timeout=10) as ws:
            state = json.loads(ws.recv(timeout=10))
        assert state["fleet"] == "beacon" and len(state["robots"]) >= 1, state
        print(f"page_smoke: {url} served the page and a state of {len(state['robots'])} robots")
        return 0
    finally:
        if gui.poll() is None:
            gui.terminate()
            try:
                gui.wait(timeout=10)
            except subprocess.TimeoutExpired:
                gui.kill()


if __name__ == "__main__":
    sys.exit(main())

"""The HTML reports in a real browser: headless Chromium, driven over the DevTools protocol.

    python .ci/browser_check.py [--out DIR] [--no-install]

Makes each report from short runs (a campaign's, a diagnosis's, an identification's), loads each
page in headless Chromium and fails (exit 1) on a console error, an uncaught exception, a resource
that failed to load, an image that did not render, or a page without a table. A full-page
screenshot of each is kept in DIR/screenshots for a person to look at; the directory is printed.
Chromium is Debian's ``chromium`` package, installed with apt-get where it is missing. Needs the
``browser`` extra (``pip install -e '.[browser]'``: websocket-client). Every socket is on loopback:
the DevTools endpoint listens on 127.0.0.1 and the pages are local files.
"""

from __future__ import annotations

import argparse
import base64
import json
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
    "--window-size=1300,900",
]


def chromium(install: bool) -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if not install:
        sys.exit("browser check: chromium is not installed (apt-get install chromium)")
    print("browser check: installing Debian's chromium", flush=True)
    env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], check=True, env=env)
    found = shutil.which("chromium")
    if not found:
        sys.exit("browser check: chromium did not install")
    return found


def heli(*args: str, cwd: Path) -> None:
    subprocess.run([sys.executable, "-m", "heli_sitl", *args], cwd=cwd, check=True)


def make_reports(work: Path) -> dict[str, Path]:
    """A campaign, a diagnosis and an identification report, each from short runs."""
    from heli_sitl.diagnose.flight import FlightPlan, fly
    from heli_sitl.effects import EffectSet
    from heli_sitl.identify import sweeps
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.recording import write_csv

    vehicle = load_vehicle()
    pages: dict[str, Path] = {}
    # identification: step 4 from two 30-s sweeps
    recs = []
    for i, ch in enumerate(("delta_lat", "delta_lon")):
        rec = sweeps.fly(vehicle, sweeps.sweep_plan(ch, duration_s=30.0, seed=11 + i))
        recs.append(work / f"{ch}.csv")
        write_csv(rec, recs[-1])
    heli("identify", "--sweep", *map(str, recs), "--report", str(work / "identify"), cwd=work)
    pages["identify"] = work / "identify" / "index.html"
    # diagnosis: a 20-s recording of a helicopter whose servos lag by 40 ms
    delay = EffectSet.from_spec([{"name": "actuator_delay", "delta_lat_s": 0.04, "delta_lon_s": 0.04}])
    write_csv(
        fly(vehicle, delay, FlightPlan(duration_s=20.0, turbulence_m_s=0.1), seed=5), work / "flight.csv"
    )
    heli("diagnose", "flight.csv", "--quiet", "--report", str(work / "diagnose"), cwd=work)
    pages["diagnose"] = work / "diagnose" / "index.html"
    # a campaign: four short identifications over two seeds and two turbulence levels
    (work / "c.toml").write_text(
        'name = "browser"\nkind = "identify"\n[missions.sweeps20]\nduration_s = 20.0\n'
        '[axes]\nmissions = ["sweeps20"]\nseeds = [1, 2]\nturbulence_sigma_m_s = [0.1, 0.3]\n'
    )
    cmd = [sys.executable, "-m", "heli_sitl", "campaign", "c.toml", "--out", "c", "--workers", "2"]
    p = subprocess.run(cmd, cwd=work, check=False)
    if p.returncode not in (0, 1):
        sys.exit(f"browser check: the campaign failed (exit {p.returncode})")
    pages["campaign"] = work / "c" / "report" / "index.html"
    return pages


class Page:
    """One DevTools page session (websocket-client)."""

    def __init__(self, ws_url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=60, suppress_origin=True)
        self.n = 0
        self.events: list[dict] = []

    def call(self, method: str, **params) -> dict:
        self.n += 1
        me = self.n
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == me:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, name: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while not any(e.get("method") == name for e in self.events):
            if time.monotonic() > end:
                raise TimeoutError(name)
            self.events.append(json.loads(self.ws.recv()))


def check_page(browser_http: str, page: Path, shot: Path) -> list[str]:
    """Load ``page``; the problems found (empty: none). Saves a full-page screenshot to ``shot``."""
    req = urllib.request.Request(f"{browser_http}/json/new?about:blank", method="PUT")  # Chrome 111 on: PUT
    with urllib.request.urlopen(req, timeout=30) as r:
        target = json.loads(r.read())
    pg = Page(target["webSocketDebuggerUrl"])
    for domain in ("Page", "Runtime", "Log", "Network"):
        pg.call(f"{domain}.enable")
    pg.call("Emulation.setDeviceMetricsOverride", width=1300, height=900, deviceScaleFactor=1, mobile=False)
    pg.call("Page.navigate", url=page.resolve().as_uri())
    pg.wait_event("Page.loadEventFired")
    time.sleep(0.5)  # late console messages of the load
    state = pg.call(
        "Runtime.evaluate",
        expression="JSON.stringify({tables: document.querySelectorAll('table').length, images: "
        "document.images.length, broken: [...document.images].filter(i => !i.complete || "
        "i.naturalWidth === 0).map(i => i.getAttribute('src'))})",
        returnByValue=True,
    )
    info = json.loads(state["result"]["value"])
    problems = []
    for e in pg.events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            problems.append(f"console error: {[a.get('value') for a in p.get('args', [])]}")
        elif m == "Runtime.exceptionThrown":
            problems.append(f"exception: {p.get('exceptionDetails', {}).get('text')}")
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            problems.append(f"console error: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif m == "Network.loadingFailed":
            problems.append(f"failed to load: {p.get('errorText')}")
    if info["broken"]:
        problems.append(f"images that did not load: {info['broken']}")
    if info["tables"] == 0:
        problems.append("no table on the page")
    metrics = pg.call("Page.getLayoutMetrics")
    size = metrics.get("cssContentSize") or metrics["contentSize"]
    clip = {
        "x": 0,
        "y": 0,
        "width": min(size["width"], 1300),
        "height": min(size["height"], 20000),
        "scale": 1,
    }
    png = pg.call("Page.captureScreenshot", format="png", clip=clip, captureBeyondViewport=True)
    shot.write_bytes(base64.b64decode(png["data"]))
    pg.ws.close()
    print(f"  {page}: {info['tables']} tables, {info['images']} images, {len(problems)} problems")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, help="keep the reports and screenshots here (default: a new temp dir)"
    )
    ap.add_argument("--no-install", action="store_true", help="do not apt-get install chromium")
    args = ap.parse_args()
    exe = chromium(not args.no_install)
    out = args.out or Path(tempfile.mkdtemp(prefix="heli-browser-check-"))
    out.mkdir(parents=True, exist_ok=True)
    shots = out / "screenshots"
    shots.mkdir(exist_ok=True)
    print(f"browser check: reports and screenshots in {out}", flush=True)
    pages = make_reports(out)
    profile = Path(tempfile.mkdtemp(prefix="heli-chromium-"))
    proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    failed = 0
    try:
        port_file = profile / "DevToolsActivePort"
        end = time.monotonic() + 60
        while not port_file.is_file() or not port_file.read_text().strip():
            if time.monotonic() > end or proc.poll() is not None:
                sys.exit("browser check: chromium did not open its DevTools port")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        http = f"http://127.0.0.1:{port}"
        for name, page in pages.items():
            problems = check_page(http, page, shots / f"{name}.png")
            for p in problems:
                print(f"  FAIL {name}: {p}")
            failed += bool(problems)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
    print(f"browser check: screenshots in {shots}")
    print(f"browser: {len(pages) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

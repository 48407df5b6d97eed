"""A screenshot of Rerun's web viewer in headless Chromium (WebGL on SwiftShader, the CPU): the check that
`secnav view --web` works for a browser on a machine without a GPU.

Needs Debian's Chromium and playwright in a throwaway virtualenv (no browser download)::

    apt-get install -y chromium
    python3 -m venv /tmp/pw && /tmp/pw/bin/pip install playwright
    .venv/bin/secnav view --web out/demo/episode.rrd &      # prints the URL
    /tmp/pw/bin/python experiments/web_snapshot.py URL docs/images/web_viewer_chromium.png

It opens the URL in a 1600x900 page, waits ``--wait`` seconds (default 75: the viewer's WASM loads, then the
recording streams in, slowly on SwiftShader; at 40 s the camera images had not arrived; Chromium's own
``--screenshot`` fires before the canvas draws), takes the screenshot and prints the page's console errors
(here: failed fetches of external resources, which the viewer survives; it falls back from WebGPU to WebGL).
Uses only the standard library and playwright (it runs outside the project's venv).
"""

from __future__ import annotations

import argparse
import sys

FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url")
    p.add_argument("out")
    p.add_argument("--wait", type=float, default=75.0, help="seconds before the screenshot (75)")
    p.add_argument("--chromium", default="/usr/bin/chromium")
    args = p.parse_args(argv)
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=FLAGS, headless=True)
        page = browser.new_page(viewport={"width": 1600, "height": 900})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(args.url)
        page.wait_for_timeout(1000 * args.wait)
        page.screenshot(path=args.out)
        canvas = page.evaluate("() => { const c = document.querySelector('canvas'); return c && [c.width, c.height] }")
        browser.close()
    print(f"{args.out} (canvas {canvas}); {len(errors)} console errors")
    for e in errors[:5]:
        print(f"  {e.splitlines()[0][:200]}")
    return 0 if canvas else 1


if __name__ == "__main__":
    sys.exit(main())

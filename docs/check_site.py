"""Open the built documentation site in headless Chromium and check that it renders.

    python docs/check_site.py site        # after `make docs`; `make docs-check` runs both

For three pages — the index, a guide with equations (the paper in the code) and an API page — it
asserts that the navigation bar, the page's sidebar links, the rendered content (MathJax's output
for an equation, a highlighted code block, an API signature) are present, and that the browser
logged no console error and no failed request. The site is served from a local HTTP server on
127.0.0.1 (MathJax loads its fonts and extensions by URL, which ``file://`` pages may not do).
Chromium is Debian's (``make chromium``), driven by Playwright without a browser download of its
own; ``CHROMIUM=/path/to/chrome`` picks another. Exit status 0 when every check holds, 1 otherwise,
2 when no Chromium is found.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import sys
import threading
from pathlib import Path

#: page → CSS selectors that must match at least one element once the page has rendered
PAGES: dict[str, dict[str, str]] = {
    "index.html": {"navigation": "nav.bd-docs-nav a.reference, .bd-header nav a.nav-link",
                   "code block": "div.highlight pre",
                   "figure": "img[src*='qualitative']"},
    "paper.html": {"navigation": ".bd-header nav a.nav-link",
                   "equation": "mjx-container",
                   "code block": "div.highlight pre",
                   "table": "table"},
    "api/depthbins.discretization.adaptive.html": {"navigation": ".bd-header nav a.nav-link",
                                                   "API signature": "dl.py.class dt.sig",
                                                   "cross-reference": "a.reference.internal code.xref"},
}

#: Chromium's flags for a closed network (no background requests, no first-run, no sandbox as root)
FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium() -> str | None:
    """The Chromium executable: ``$CHROMIUM``, else Debian's on the ``PATH``."""
    found = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    return found if found and Path(found).exists() else None


def _serve(site: Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}/"


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # the checks report what matters
        pass


def check(site: Path, executable: str, pages: dict[str, dict[str, str]] = PAGES, timeout_ms: int = 30_000) -> list[str]:
    """Every failed check of every page, as one line each (empty: the site renders)."""
    from playwright.sync_api import sync_playwright

    site = Path(site)
    problems: list[str] = []
    for page_name in pages:
        if not (site / page_name).is_file():
            problems.append(f"{page_name}: not in {site} (was the site built?)")
    if problems:
        return problems
    server, base = _serve(site)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=executable, args=FLAGS, headless=True)
            try:
                for page_name, selectors in pages.items():
                    page = browser.new_page()
                    errors: list[str] = []
                    page.on("console", lambda m, errors=errors: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
                    page.on("pageerror", lambda e, errors=errors: errors.append(f"page error: {e}"))
                    page.on("requestfailed", lambda r, errors=errors: errors.append(f"request failed: {r.url} ({r.failure})"))
                    page.on("response", lambda r, errors=errors: errors.append(f"HTTP {r.status}: {r.url}") if r.status >= 400 else None)
                    response = page.goto(base + page_name, wait_until="networkidle", timeout=timeout_ms)
                    if response is None or response.status != 200:
                        problems.append(f"{page_name}: HTTP {None if response is None else response.status}")
                    if "equation" in selectors:  # MathJax typesets after the load event
                        try:
                            page.wait_for_selector(selectors["equation"], timeout=timeout_ms)
                        except Exception:
                            pass
                    for what, selector in selectors.items():
                        if page.locator(selector).count() == 0:
                            problems.append(f"{page_name}: no {what} ({selector})")
                    if "equation" in selectors and page.locator("mjx-merror, .MathJax_Error").count():
                        problems.append(f"{page_name}: MathJax could not typeset an equation")
                    problems += [f"{page_name}: {e}" for e in errors]
                    page.close()
            finally:
                browser.close()
    finally:
        server.shutdown()
    return problems


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    site = Path(args[0] if args else "site")
    executable = chromium()
    if executable is None:
        print("docs-check: no Chromium found (make chromium installs Debian's; CHROMIUM= names another)", file=sys.stderr)
        return 2
    problems = check(site, executable)
    for line in problems:
        print(f"docs-check: {line}", file=sys.stderr)
    if not problems:
        print(f"docs-check: {', '.join(PAGES)} render in {executable} without console errors")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

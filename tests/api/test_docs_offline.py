"""/docs and /redoc work on a robot network with no internet: every page and every file they load is ours.

Against a real uvicorn: each page's HTML is parsed, every URL it references (scripts, styles, icons, the
OpenAPI document, and the URLs inside its inline script) must be on this server and be served by it, and the
stylesheets those pages load may reference nothing outside it either. The scripts are the projects' own
bundles, vendored by fastapi-offline; the URLs inside them are JSON-schema identifiers and links, not loads.
"""

from __future__ import annotations

import re
import secrets
from html.parser import HTMLParser
from urllib.parse import urljoin, urlsplit

import httpx

from service.access import HttpAccess
from service.api import create_app
from tests.api.conftest import running_daemon
from tests.api.server import serve

PAGES = ("/docs", "/redoc")


class References(HTMLParser):
    """Every URL an HTML page would load or link to, and the text of its inline scripts."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.scripts: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("src", "href", "spec-url", "action", "data", "poster") and value:
                self.urls.append(value)
        self._in_script = tag == "script"

    def handle_endtag(self, tag: str) -> None:
        self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script and data.strip():
            self.scripts.append(data)


def external(base: str, url: str) -> bool:
    """True if `url`, as a browser resolves it against `base`, is on another host."""
    return urlsplit(urljoin(base, url)).netloc != urlsplit(base).netloc


async def test_docs_and_redoc_load_nothing_from_elsewhere() -> None:
    async with running_daemon(None) as d, serve(create_app(d.controller)) as url, \
            httpx.AsyncClient(base_url=url, timeout=20.0) as client:
        loaded: set[str] = set()
        for page in PAGES:
            r = await client.get(page)
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/html"), (page, r.text)
            refs = References()
            refs.feed(r.text)
            # The inline script names the OpenAPI document and Swagger UI's settings.
            inline = [m for s in refs.scripts for m in re.findall(r"""(?:url|Url)\s*:\s*['"]([^'"]+)['"]""", s)]
            assert refs.urls, page
            for ref in refs.urls + inline:
                assert not external(url + page, ref), (page, ref)
                loaded.add(urljoin(url + page, ref))
            assert not re.search(r"https?://|//[a-z]", " ".join(refs.scripts)), (page, refs.scripts)
            if page == "/docs":
                # Swagger UI would otherwise show a badge image from validator.swagger.io.
                assert '"validatorUrl": null' in r.text
        assert any(u.endswith("/openapi.json") for u in loaded)
        assert any(u.endswith(".js") for u in loaded) and any(u.endswith(".css") for u in loaded)
        for ref in sorted(loaded):
            r = await client.get(ref)
            assert r.status_code == 200 and r.content, (ref, r.status_code)
            if ref.endswith(".css"):
                for target in re.findall(r"url\(\s*['\"]?([^'\")]+)", r.text):
                    assert target.startswith("data:") or not external(ref, target), (ref, target)
            if ref.endswith(".js"):
                assert r.headers["content-type"].startswith("text/javascript"), ref
                assert len(r.content) > 100_000, f"{ref}: not the bundle ({len(r.content)} bytes)"


async def test_the_docs_assets_are_a_fixed_list() -> None:
    async with running_daemon(None) as d, serve(create_app(d.controller)) as url, \
            httpx.AsyncClient(base_url=url, timeout=20.0) as client:
        for name in ("core.py", "..%2f..%2fapp.py", "%2e%2e%2fconsts.py", "favicon.png.bak"):
            r = await client.get(f"/docs/assets/{name}")
            assert r.status_code == 404, (name, r.status_code)
            assert r.json()["detail"]["error"] == "not_found"


async def test_with_tokens_the_docs_need_the_observe_token() -> None:
    observe = secrets.token_urlsafe(32)
    access = HttpAccess(command_token=secrets.token_urlsafe(32), observe_token=observe)
    async with running_daemon(None) as d, serve(create_app(d.controller, access=access)) as url, \
            httpx.AsyncClient(base_url=url, timeout=20.0) as client:
        for path in (*PAGES, "/openapi.json", "/docs/assets/swagger-ui-bundle.js"):
            assert (await client.get(path)).status_code == 401, path
            assert (await client.get(path, headers={"Authorization": f"Bearer {observe}"})).status_code == 200, path

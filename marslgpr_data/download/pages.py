"""Web pages a server answers instead of a file: a confirmation to pass, or a refusal to report.

Google Drive answers a large file's download link with a page ("can't scan this file for
viruses") whose form, submitted, gives the file; older pages set a ``download_warning_*``
cookie and link the same URL with ``confirm=TOKEN``. Other pages (a used-up download quota, a
sign-in or permission page, anything else) are not the file. All of it is told from what the
server answers, never from its host name, and no page is ever written where the file goes.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from urllib.parse import urlencode, urljoin, urlsplit, urlunsplit

import requests

PAGE_STATUSES = frozenset({200, 206, 401, 403, 429})
"""Answers whose HTML body says why they are not the file (a 404's page says nothing more than 404)."""
MAX_PAGE_BYTES = 1 << 20
"""The most of a page that is read: a confirmation page is a few kB."""
QUOTA_TEXT = "too many users have viewed or downloaded this file recently"
_SIGN_IN = re.compile(r"\b(sign in|you need access|request access|need permission|access denied)\b", re.IGNORECASE)


class NotTheFileError(Exception):
    """The server answered a page that is not the file (``kind``: ``quota``, ``permission``, ``page``)."""

    def __init__(self, url: str, kind: str, what: str) -> None:
        self.url = url
        self.kind = kind
        super().__init__(f"{url}: answered {what}, not the file")


def is_page(response: requests.Response, path: str) -> bool:
    """The answer is a web page rather than the file (unless the file is itself a page)."""
    kind = response.headers.get("Content-Type", "").split(";")[0].strip().lower()
    html = kind in ("text/html", "application/xhtml+xml")
    return html and response.status_code in PAGE_STATUSES and not path.lower().endswith((".html", ".htm"))


class _Page(HTMLParser):
    """What a page offers: its title, its text, its forms (action, method, fields) and links."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.title = ""
        self.text: list[str] = []
        self.forms: list[tuple[dict[str, str], dict[str, str]]] = []
        self.links: list[str] = []
        self._in_title = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = {k: v or "" for k, v in attrs}
        if tag == "title":
            self._in_title = True
        elif tag == "form":
            self.forms.append((values, {}))
        elif tag == "input" and self.forms and values.get("name"):
            self.forms[-1][1][values["name"]] = values.get("value", "")
        elif tag == "a" and values.get("href"):
            self.links.append(values["href"])

    def handle_endtag(self, tag: str) -> None:
        if tag == "title":
            self._in_title = False

    def handle_data(self, data: str) -> None:
        if self._in_title:
            self.title += data
        self.text.append(data)


def _parse(body: bytes, encoding: str | None) -> _Page:
    page = _Page()
    page.feed(body.decode(encoding or "utf-8", errors="replace"))
    page.close()
    return page


def _with_query(url: str, extra: dict[str, str]) -> str:
    parts = urlsplit(url)
    query = "&".join(q for q in (parts.query, urlencode(extra)) if q)
    return urlunsplit(parts._replace(query=query))


def next_url(response: requests.Response, body: bytes) -> str:
    """Where the confirmation page ``body`` of ``response`` leads (the file, with this session's
    cookies); ``NotTheFileError`` for a page that leads nowhere: a used-up quota, a sign-in or
    permission page, any other page."""
    url = response.url
    page = _parse(body, response.encoding)
    text = " ".join(" ".join(page.text).split())
    if QUOTA_TEXT in text.lower():
        raise NotTheFileError(url, "quota", f'a "{QUOTA_TEXT.capitalize()}" page (its download quota is used up)')
    if response.status_code in (200, 206):
        for attrs, fields in page.forms:
            is_download = attrs.get("id") == "download-form" or "confirm" in fields
            if is_download and attrs.get("method", "get").lower() == "get":
                return _with_query(urljoin(url, attrs.get("action") or url), fields)
        for href in page.links:
            if "confirm=" in href and "export=download" in href:
                return urljoin(url, href)
        token = next((v for k, v in response.cookies.items() if k.startswith("download_warning")), None)
        if token:
            return _with_query(url, {"confirm": token})
    # After the forms: a confirmation page has a "Sign in" button too.
    if response.status_code in (401, 403) or _SIGN_IN.search(text):
        raise NotTheFileError(url, "permission", "a sign-in or permission page (it is not shared with everyone)")
    title = " ".join(page.title.split())[:80]
    raise NotTheFileError(url, "page", f"a web page (HTTP {response.status_code}, title {title!r})")

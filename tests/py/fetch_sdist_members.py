#!/usr/bin/env python3
"""Fetch test files that registry packages ship inside their sdists (used by tests/setup.sh).

Usage: fetch_sdist_members.py INDEX_URL < ROWS
ROWS: one per line, "project sdist sdist_sha256 member out size sha256".

`pip download --no-binary :all:` would prepare each sdist's metadata (for faery: build maturin from
source with cargo, far too slow). Instead, look the sdist up in the configured simple index (PEP 691
JSON, PEP 503 HTML fallback), download it, check its sha256 and unpack only the members needed.
Files already present with the right size are left alone.
"""

import hashlib
import html.parser
import json
import os
import shutil
import sys
import tarfile
import tempfile
import urllib.parse
import urllib.request


def sdist_url(index: str, project: str, sdist: str) -> str:
    page_url = index.rstrip("/") + f"/{project}/"
    request = urllib.request.Request(page_url, headers={
        "Accept": "application/vnd.pypi.simple.v1+json, text/html;q=0.1"})
    with urllib.request.urlopen(request, timeout=120) as response:
        body = response.read()
        ctype = response.headers.get("Content-Type", "")
    if "json" in ctype:
        for f in json.loads(body)["files"]:
            if f["filename"] == sdist:
                return urllib.parse.urljoin(page_url, f["url"])
    else:
        found = []

        class Links(html.parser.HTMLParser):
            def handle_starttag(self, tag, attrs):
                href = dict(attrs).get("href") or ""
                if tag == "a" and urllib.parse.urlparse(href).path.endswith("/" + sdist):
                    found.append(urllib.parse.urljoin(page_url, href))

        Links().feed(body.decode("utf-8", "replace"))
        if found:
            return found[0]
    sys.exit(f"[setup] {sdist} not found in {page_url}")


def main() -> int:
    index = sys.argv[1]
    rows = [line.split() for line in sys.stdin.read().splitlines() if line.strip()]
    with tempfile.TemporaryDirectory() as tmp:
        fetched = {}
        for project, sdist, sdist_sha, member, out, size, sha in rows:
            if os.path.isfile(out) and os.path.getsize(out) == int(size):
                continue
            if sdist not in fetched:
                path = os.path.join(tmp, sdist)
                digest = hashlib.sha256()
                with urllib.request.urlopen(sdist_url(index, project, sdist), timeout=600) as response, open(path, "wb") as f:
                    while chunk := response.read(1 << 20):
                        digest.update(chunk)
                        f.write(chunk)
                if digest.hexdigest() != sdist_sha:
                    sys.exit(f"[setup] sha256 mismatch for {sdist}: {digest.hexdigest()}")
                fetched[sdist] = path
            os.makedirs(os.path.dirname(out), exist_ok=True)
            with tarfile.open(fetched[sdist], "r:gz") as tar:
                src = tar.extractfile(tar.getmember(member))
                partial = out + ".partial"
                with open(partial, "wb") as f:
                    shutil.copyfileobj(src, f)
            data_sha = hashlib.sha256(open(partial, "rb").read()).hexdigest()
            if os.path.getsize(partial) != int(size) or data_sha != sha:
                os.remove(partial)
                sys.exit(f"[setup] unexpected {member} (size/sha256 mismatch)")
            os.replace(partial, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

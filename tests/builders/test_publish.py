"""``egotraj publish`` against a loopback Hub speaking the endpoints huggingface-hub uses."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class _MockHub:
    def __init__(self):
        self.calls = []
        hub = self

        class H(BaseHTTPRequestHandler):
            def _send(self, code, obj):
                b = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(b)))
                self.end_headers()
                self.wfile.write(b)

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
                hub.calls.append((self.path, body))
                base = f"http://127.0.0.1:{self.server.server_address[1]}"
                if self.path == "/api/repos/create":
                    return self._send(200, {"url": f"{base}/datasets/me/egotraj"})
                if self.path == "/api/validate-yaml":
                    return self._send(200, {"errors": [], "warnings": []})
                if "/preupload/" in self.path:
                    files = json.loads(body)["files"]
                    return self._send(200, {"files": [{"path": f["path"], "uploadMode": "regular",
                                                       "shouldIgnore": False} for f in files]})
                if "/commit/" in self.path:
                    return self._send(200, {"commitUrl": f"{base}/datasets/me/egotraj/commit/{'a' * 40}",
                                            "commitOid": "a" * 40})
                return self._send(404, {"error": self.path})

            def do_GET(self):
                hub.calls.append((self.path, b""))
                self._send(404, {"error": self.path})

            def log_message(self, *a):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()


def test_publish_against_a_loopback_hub(tiny_dataset, monkeypatch):
    out, _ = tiny_dataset
    monkeypatch.setenv("HF_HUB_DISABLE_XET", "1")
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    import huggingface_hub.constants as c

    monkeypatch.setattr(c, "HF_HUB_OFFLINE", False)
    hub = _MockHub()
    from egotraj_builders.publish import publish

    url = publish(out, "me/egotraj", endpoint=hub.url, token="hf_dummy")
    hub.server.shutdown()
    assert url.endswith("/datasets/me/egotraj")
    paths = [p for p, _ in hub.calls]
    assert "/api/repos/create" in paths and any("/commit/main" in p for p in paths)
    commit = next(b for p, b in hub.calls if "/commit/main" in p).decode()
    ops = [json.loads(line) for line in commit.splitlines() if line.strip()]
    uploaded = {o["value"]["path"] for o in ops if o.get("key") == "file"}
    assert {"README.md", "manifest.json", "stats.json"} <= uploaded
    assert {f"data/{p.name}" for p in (out / "data").glob("*.tar")} <= uploaded
    assert not any(".work" in u or "failures" in u for u in uploaded)

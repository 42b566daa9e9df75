"""A loopback chat-completions server for the LLM backends: queued replies, or answers by prompt."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def paper_answers(body: dict) -> str:
    """What a compliant model would answer to each of the package's prompts (object, localise, describe)."""
    system = body["messages"][0]["content"]
    user = body["messages"][1]["content"]
    text = user if isinstance(user, str) else next(p["text"] for p in user if p["type"] == "text")
    n_images = 0 if isinstance(user, str) else sum(p["type"] == "image_url" for p in user)
    if "rigid" in system:
        words = text.split(" the ", 1)[-1].split()
        return json.dumps({"object": words[0].strip(".") if words else "object", "rigid": "towel" not in text})
    if "Describe" in system:
        obj = text.split("Object:", 1)[-1].strip()
        return json.dumps({"description": f"C lifts the {obj}.", "start": 1, "end": max(1, n_images - 2)})
    return json.dumps({"start": 1, "end": max(1, n_images - 2)})


class FakeChat:
    """Replies are queued ``(status, content)`` pairs, else ``answer(body)``; requests are recorded."""

    def __init__(self, answer=None):
        self.replies: list[tuple[int, str]] = []
        self.requests: list[dict] = []
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                fake.requests.append({"path": self.path, "auth": self.headers.get("Authorization"), "body": body})
                if fake.replies:
                    status, content = fake.replies.pop(0)
                else:
                    status, content = 200, answer(body) if answer else "{}"
                payload = json.dumps({"id": "x", "object": "chat.completion", "model": body["model"],
                                      "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                                                   "finish_reason": "stop"}]}).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

            def log_message(self, *a):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()

"""Peg-hole matching through an OpenAI-compatible chat-completions server (vLLM, SGLang).

Each query is one request with the paper's prompt, images as base64 PNG data URLs in
order between the sentences, ``max_tokens`` 1, temperature 0, and ``logprobs`` with
``top_logprobs``; Yes or No and its probability are read from the first token's top
log-probabilities. Such servers cache shared prompt prefixes themselves.

Only the standard library is used (``urllib``). Transient failures (connection errors,
timeouts, HTTP 429 and 5xx) are retried with exponential backoff; other HTTP errors are
configuration problems and are reported at once.
"""

from __future__ import annotations

import base64
import json
import math
import os
import ssl
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import DeviceError, InputError
from bt_insert.scoring.answer import Answer
from bt_insert.scoring.prompt import PromptLayout, Variant, layout, object_images
from bt_insert.views import ViewPair

RETRY_STATUS = frozenset({408, 429, 500, 502, 503, 504})


def png_data_url(image: NDArray[np.uint8]) -> str:
    """Encodes an RGB image as a ``data:image/png;base64,...`` URL.

    Args:
        image: (H, W, 3) uint8 RGB.

    Returns:
        The data URL.
    """
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise InputError("cannot encode an image as PNG")
    return "data:image/png;base64," + base64.b64encode(encoded.tobytes()).decode("ascii")


def chat_content(prompt: PromptLayout, images: Sequence[NDArray[np.uint8]]) -> list[dict[str, Any]]:
    """The user message as content parts: each image, then its sentence; the question last.

    Args:
        prompt: The layout.
        images: One image per slot, peg images first.

    Returns:
        OpenAI chat content parts.
    """
    parts: list[dict[str, Any]] = []
    for image, sentence in zip(images, prompt.sentences, strict=True):
        parts.append({"type": "image_url", "image_url": {"url": png_data_url(image)}})
        parts.append({"type": "text", "text": f" {sentence}\n"})
    parts.append({"type": "text", "text": prompt.question})
    return parts


def answer_from_logprobs(top_logprobs: list[dict[str, Any]]) -> Answer:
    """Reads Yes/No from the first token's top log-probabilities.

    Token strings are compared after stripping whitespace (tokenizers mark a leading
    space differently); the most likely spelling of each answer counts.

    Args:
        top_logprobs: Entries ``{"token": str, "logprob": float}``.

    Returns:
        The more likely of Yes and No, with its probability.

    Raises:
        DeviceError: If neither Yes nor No is among the entries.
    """
    best: dict[str, float] = {}
    for entry in top_logprobs:
        token = str(entry.get("token", "")).strip()
        if token in ("Yes", "No"):
            logprob = float(entry["logprob"])
            best[token] = max(best.get(token, -math.inf), logprob)
    if not best:
        seen = [entry.get("token") for entry in top_logprobs]
        raise DeviceError(
            f"remote scorer: neither Yes nor No among the top log-probabilities {seen}"
        )
    p_yes = math.exp(best.get("Yes", -math.inf))
    p_no = math.exp(best.get("No", -math.inf))
    return (
        Answer(yes=True, probability=p_yes) if p_yes > p_no else Answer(yes=False, probability=p_no)
    )


class RemoteScorer:
    """Asks an OpenAI-compatible server the paper's question, one request per candidate.

    Args:
        url: Base URL of the API, e.g. ``http://127.0.0.1:8000/v1``.
        model: Model name the server knows.
        api_key_env: Environment variable holding the API key; no key is sent when unset.
        timeout_s: Timeout of one request.
        retries: Extra attempts after a transient failure.
        verify_tls: Verify the server certificate for https (turn off only for a test
            server with a self-signed certificate).
        top_logprobs: Number of top log-probabilities requested (Yes and No must be among
            them).
        variant: Prompt variant.
        backoff_s: First retry delay; it doubles on every further retry.
        sleep: Sleeps between retries (injected by tests).

    Raises:
        InputError: If the URL or a setting is invalid.
    """

    name = "remote"

    def __init__(
        self,
        url: str,
        model: str,
        api_key_env: str = "BT_INSERT_API_KEY",
        timeout_s: float = 60.0,
        retries: int = 2,
        verify_tls: bool = True,
        top_logprobs: int = 20,
        *,
        variant: Variant = "two",
        backoff_s: float = 0.5,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not url.startswith(("http://", "https://")):
            raise InputError(
                f"scoring.remote.url: must start with http:// or https://, got {url!r}"
            )
        if timeout_s <= 0 or retries < 0 or top_logprobs < 2 or backoff_s < 0:
            raise InputError(
                "scoring.remote: timeout_s must be > 0, retries >= 0, top_logprobs >= 2"
            )
        self.endpoint = url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key_env = api_key_env
        self.timeout_s = timeout_s
        self.retries = retries
        self.top_logprobs = top_logprobs
        self.layout = layout(variant)
        self.backoff_s = backoff_s
        self._sleep = sleep
        self._tls = ssl.create_default_context()
        if not verify_tls:
            self._tls.check_hostname = False
            self._tls.verify_mode = ssl.CERT_NONE

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """One request per hole.

        Args:
            peg: Views of the peg.
            holes: Views of the candidate holes.

        Returns:
            One answer per hole.

        Raises:
            DeviceError: If the server fails or answers without usable log-probabilities.
            InputError: If the server rejects the request (bad model name, key...).
        """
        peg_images = object_images(peg, self.layout)
        return [self.ask([*peg_images, *object_images(hole, self.layout)]) for hole in holes]

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """The same question for each rotated canonical hole crop.

        Args:
            peg: Views of the peg.
            rotations: Rotated canonical hole crops with the hole's angled view.

        Returns:
            One answer per rotation.

        Raises:
            DeviceError: If the server fails or answers without usable log-probabilities.
            InputError: If the server rejects the request.
        """
        return self.score_holes(peg, rotations)

    def request_body(self, images: Sequence[NDArray[np.uint8]]) -> dict[str, Any]:
        """The chat-completions request for one query.

        Args:
            images: One image per prompt slot, peg images first.

        Returns:
            The JSON body.
        """
        return {
            "model": self.model,
            "messages": [{"role": "user", "content": chat_content(self.layout, images)}],
            "max_tokens": 1,
            "temperature": 0,
            "logprobs": True,
            "top_logprobs": self.top_logprobs,
        }

    def ask(self, images: Sequence[NDArray[np.uint8]]) -> Answer:
        """Sends one query and reads the answer.

        Args:
            images: One image per prompt slot, peg images first.

        Returns:
            The answer.

        Raises:
            DeviceError: If the server fails or answers without usable log-probabilities.
            InputError: If the server rejects the request.
        """
        reply = self._post(self.request_body(images))
        try:
            content = reply["choices"][0]["logprobs"]["content"]
        except (KeyError, IndexError, TypeError):
            content = None
        if not content or not isinstance(content, list) or "top_logprobs" not in content[0]:
            raise DeviceError(
                f"remote scorer: {self.endpoint} answered without logprobs; the server must "
                "support logprobs/top_logprobs on chat completions"
            )
        return answer_from_logprobs(list(content[0]["top_logprobs"]))

    def _post(self, body: dict[str, Any]) -> dict[str, Any]:
        data = json.dumps(body).encode("utf-8")
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        last_problem = ""
        for attempt in range(self.retries + 1):
            if attempt > 0:
                self._sleep(self.backoff_s * 2 ** (attempt - 1))
            request = urllib.request.Request(
                self.endpoint, data=data, headers=headers, method="POST"
            )
            try:
                with urllib.request.urlopen(
                    request, timeout=self.timeout_s, context=self._tls
                ) as response:
                    payload = response.read()
            except urllib.error.HTTPError as error:
                detail = error.read().decode("utf-8", "replace")[:300]
                if error.code not in RETRY_STATUS:
                    raise InputError(
                        f"remote scorer: {self.endpoint} rejected the request with HTTP "
                        f"{error.code}: {detail}"
                    ) from None
                last_problem = f"HTTP {error.code}: {detail}"
                continue
            except (urllib.error.URLError, TimeoutError, ConnectionError) as error:
                last_problem = str(getattr(error, "reason", error))
                continue
            try:
                reply = json.loads(payload)
            except json.JSONDecodeError:
                raise DeviceError(
                    f"remote scorer: {self.endpoint} answered with invalid JSON"
                ) from None
            if not isinstance(reply, dict):
                raise DeviceError(f"remote scorer: {self.endpoint} answered with a non-object JSON")
            return reply
        raise DeviceError(
            f"remote scorer: {self.endpoint} failed after {self.retries + 1} attempts: "
            f"{last_problem}"
        )

"""The app's whole HTTP API fuzzed with schemathesis from its own OpenAPI schema, against a real uvicorn.

Every operation of ``/api/openapi.json`` gets ``MAX_EXAMPLES`` generated requests (valid and
invalid ones, derandomized: the same in every run) sent to a real server on 127.0.0.1. Each
response must not be a 5xx and must conform to the schema: its status code documented, its body
valid against the documented model (errors are ``{"error", "status"}``), its content type
declared. Half the valid requests name the bundled sample model, so that previews really render
and jobs really queue. Job requests are real but cannot pile up: the worker is not started and at most
``max_pending_jobs`` wait (then 429); previews render at most one small view. Afterwards the
server still answers ``/api/health``.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Iterator

import pytest

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
schemathesis = pytest.importorskip("schemathesis", reason="the test extra (schemathesis) is not installed")
import httpx  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.errors import Unsatisfiable  # noqa: E402

from viewvote.app.schemas import AppLimits  # noqa: E402
from viewvote.app.server import create_app, serve_in_thread  # noqa: E402
from viewvote.app.uploads import MiB, UploadLimits  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::viewvote.MissingTextureWarning")

MAX_EXAMPLES = 25
"""Generated requests per operation and mode (x 2 modes x 27 operations: about 40 s on two cores)."""
LIMITS = AppLimits(
    upload=UploadLimits(max_upload_bytes=1 * MiB, max_negative_images=4),
    max_views=64,
    max_image_size=64,
    max_networks=2,
    max_pending_jobs=3,
    max_preview_views=1,
    max_bootstrap=10,
    body_read_timeout_s=5.0,
)


MODES = (schemathesis.GenerationMode.POSITIVE, schemathesis.GenerationMode.NEGATIVE)
"""Requests that the schema allows and requests that it forbids (these must be refused with a 4xx)."""
CHECKS = [
    schemathesis.checks.not_a_server_error,
    schemathesis.checks.status_code_conformance,
    schemathesis.checks.content_type_conformance,
    schemathesis.checks.response_schema_conformance,
    schemathesis.checks.response_headers_conformance,
    schemathesis.checks.negative_data_rejection,
]
"""What every response must satisfy. Not ``positive_data_acceptance``: a schema-valid request may
name an id that does not exist or send bytes that are no model, and is rightly refused (404, 415, 422)."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    root = tmp_path_factory.mktemp("schema")
    app = create_app(root / "viewvote.db", root / "uploads", LIMITS, start_worker=False)
    with serve_in_thread(app, LIMITS) as url:
        yield url


KNOWN_IDS = {"model": "sample-frying_pan", "scene": "sample-frying_pans"}
"""The bundled sample model and sample scene, by the body field and the path parameter (``<key>_id``) that name them."""


def with_known_model(case, use: bool):
    """``case`` naming the bundled sample model and scene (so that previews render and jobs queue) when ``use``."""
    if use:
        for key, known in KNOWN_IDS.items():
            if isinstance(case.body, dict) and key in case.body:
                case.body = {**case.body, key: known}
            if case.path_parameters and f"{key}_id" in case.path_parameters:
                case.path_parameters = {**case.path_parameters, f"{key}_id": known}
    return case


def operations(url: str) -> list:
    schema = schemathesis.openapi.from_url(f"{url}/api/openapi.json")
    return [result.ok() for result in schema.get_all_operations()]


def test_api_conforms_to_its_schema(server: str) -> None:
    failures: list[str] = []
    tried: Counter[str] = Counter()
    ops = operations(server)
    assert len(ops) >= 25, [op.label for op in ops]
    for operation, mode in itertools.product(ops, MODES):
        strategy = operation.as_strategy(mode)
        if mode is schemathesis.GenerationMode.POSITIVE:  # half the valid requests name a model and a scene that exist
            strategy = st.tuples(strategy, st.booleans()).map(lambda pair: with_known_model(*pair))

        @given(case=strategy)
        @settings(
            max_examples=MAX_EXAMPLES,
            derandomize=True,
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
        def check(case) -> None:
            tried[case.operation.label] += 1
            case.call_and_validate(timeout=30, checks=CHECKS)

        try:
            check()
        except Unsatisfiable:  # no request can break this operation's schema (no body, no constrained parameter)
            assert mode is schemathesis.GenerationMode.NEGATIVE, operation.label
        except (Exception, BaseExceptionGroup) as exc:  # every operation is tried; the failures are reported together
            failures.append(f"{operation.label} ({mode.value} data): {exc}")
    print(f"schemathesis: {sum(tried.values())} requests to {len(tried)} operations: {dict(tried)}")
    assert not failures, "\n\n".join(failures)
    health = httpx.get(f"{server}/api/health", timeout=10)
    assert health.status_code == 200 and health.json()["ok"] is True

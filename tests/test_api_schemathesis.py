"""Schemathesis against the API's own OpenAPI spec (issue 16, defect 7).

Every generated request — valid and invalid — must be answered with a status code the
spec declares and a body matching that answer's declared schema, and never a 5xx.
Deterministic (derandomized) and bounded (a few examples per operation).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from conftest import make_action_sim
from hypothesis import HealthCheck, settings

schemathesis = pytest.importorskip("schemathesis")

from console.server.api import create_app  # noqa: E402
from console.server.api import routes as api_routes  # noqa: E402
from console.server.runner import Runner  # noqa: E402


@pytest.fixture
def api_app(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    monkeypatch.setattr(api_routes, "COMMAND_TIMEOUT_S", 0.5)  # a long step is answered 202
    runner = Runner(make_action_sim(), paused=True, max_resets_per_minute=1000).start()
    try:
        yield create_app(runner)
    finally:
        runner.stop()


@pytest.fixture
def api_schema(api_app: Any) -> Any:
    return schemathesis.openapi.from_asgi("/openapi.json", api_app)


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=10, derandomize=True, deadline=None, database=None,
          suppress_health_check=list(HealthCheck))
def test_every_answer_matches_the_spec(case: Any) -> None:
    # Every check but "schema-valid data is accepted": a request the spec allows can still
    # be refused by the run it reaches (a vehicle name this fleet lacks, a value outside
    # this scenario's range): a 422 naming the field, by design.
    from schemathesis.checks import positive_data_acceptance

    case.call_and_validate(excluded_checks=[positive_data_acceptance])


def test_stateful_sequences_match_the_spec(api_app: Any, api_schema: Any) -> None:
    """Sequences along the spec's links (the state names a vehicle; read it, cut or
    restore its radio), every answer checked, and the state still readable after each."""
    from fastapi.testclient import TestClient
    from schemathesis.checks import positive_data_acceptance

    base = api_schema.as_state_machine()
    reader = TestClient(api_app)

    class Workflow(base):  # type: ignore[misc, valid-type]
        def validate_response(self, response: Any, case: Any,
                              additional_checks: Any = None, **kwargs: Any) -> None:
            case.validate_response(response, excluded_checks=[positive_data_acceptance],
                                   transport_kwargs=kwargs or None)
            assert reader.get("/api/state").status_code == 200

    Workflow.run(settings=settings(max_examples=10, stateful_step_count=5,
                                   derandomize=True, deadline=None, database=None,
                                   suppress_health_check=list(HealthCheck)))

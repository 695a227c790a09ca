"""What-if evaluation through a rocksupport server (EvaluateLayout) when viewing a job."""
from __future__ import annotations

from compute.errors import InputError


def remote_evaluator(server: str, job_id: str):
    """An evaluator for DesignModel that asks the server's EvaluateLayout."""
    try:
        from compute.service import client
    except ImportError as e:
        raise InputError(f"--server: the gRPC client is not available ({e})") from None
    fn = getattr(client, "evaluate_layout", None)
    if fn is None:
        raise InputError("--server: this client has no evaluate_layout()")

    def evaluate(sets, planes, bolts, config):
        return fn(server, job_id, bolts, config)

    return evaluate

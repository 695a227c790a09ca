"""Service errors: each carries the gRPC status code its message goes out with."""
from __future__ import annotations

import grpc


class ServiceError(Exception):
    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


def invalid(msg: str) -> ServiceError:
    return ServiceError(grpc.StatusCode.INVALID_ARGUMENT, msg)


def not_found(msg: str) -> ServiceError:
    return ServiceError(grpc.StatusCode.NOT_FOUND, msg)


def precondition(msg: str) -> ServiceError:
    return ServiceError(grpc.StatusCode.FAILED_PRECONDITION, msg)


def exhausted(msg: str) -> ServiceError:
    return ServiceError(grpc.StatusCode.RESOURCE_EXHAUSTED, msg)


def denied(msg: str) -> ServiceError:
    return ServiceError(grpc.StatusCode.PERMISSION_DENIED, msg)

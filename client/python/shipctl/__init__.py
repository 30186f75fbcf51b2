"""Python client of the shipctl.v1.ShipControl gRPC service.

    from shipctl import ShipControlClient, pb

``pb`` holds every shipctl.v1 message and enum (pb.Pose, pb.StepRequest,
pb.OBSERVER_KIND_EKF...); the generated modules themselves are shipctl.v1.*_pb2
and shipctl.v1.control_service_pb2_grpc. shipctl.plant is a simulated ship for
scripted clients (needs numpy).
"""

from importlib import metadata as _metadata

from shipctl.client import (RETRY_AFTER_HEADER, SESSION_HEADER, ControlStream,
                            ShipControlClient, failure_text, pb, retry_hint_s)

try:
    __version__ = _metadata.version("shipctl")
except _metadata.PackageNotFoundError:  # imported from a build tree, not installed
    __version__ = "0+unknown"

__all__ = ["ControlStream", "RETRY_AFTER_HEADER", "SESSION_HEADER", "ShipControlClient",
           "failure_text", "pb", "retry_hint_s", "__version__"]

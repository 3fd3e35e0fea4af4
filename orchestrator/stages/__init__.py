"""niswarm.orchestrator.stages: what stands between the slaves.

Every feature that changes a signal between the FMUs of a run is a *stage* here (the
protocol: :mod:`niswarm.orchestrator.master`'s :class:`~niswarm.orchestrator.master.Signal`
and stage protocols): the Loco Positioning sensor (:class:`PositionNoise`,
:class:`PositionOutliers`, :class:`FixHold`), the on-board estimators
(:class:`OnboardEstimator`, :class:`CommandKalmanFilter`), the radio (:class:`RadioLink`
uplink, :class:`PositionDelay` its latency, :class:`CommandDownlink`, the decentralised
:class:`LinkNetwork`), the air (:class:`WindField`) and agent failures
(:class:`AgentFailures`).  :data:`FEATURES` registers each with its scenario section, its
builder, its latency for the certificate and why an exported swarm cannot carry it; the
run pipeline builds them in that order.  Randomness comes from one seeded stream per
source (:class:`RandomStream`).
"""

from ._channel import BernoulliLoss, GilbertElliottLoss, LinkStatistics, LossProcess, RadioLink
from ._command_kalman import CommandKalmanFilter
from ._downlink import CommandDownlink
from ._failures import (
    LANDING_POSITION_GAIN,
    LANDING_VELOCITY_GAIN,
    AgentFailures,
    FailureEvent,
    certify_remaining,
    planned_removals,
    remaining_topology,
)
from ._links import Channel, DirectedLinkStatistics, LinkNetwork
from ._onboard import EstimatorStatistics, OnboardEstimator
from ._position import FixHold, PositionDelay, PositionNoise, PositionOutliers
from ._registry import FEATURES, BuildContext, Feature, build_stages, export_refusals, loss_process
from ._streams import RandomStream, link_generator, stream_generator
from ._wind import DrydenTurbulence, ShapingFilter, WindField, WindSource, dryden_filter

__all__ = [
    "FEATURES", "LANDING_POSITION_GAIN", "LANDING_VELOCITY_GAIN", "AgentFailures",
    "BernoulliLoss", "BuildContext", "Channel", "CommandDownlink", "CommandKalmanFilter",
    "DirectedLinkStatistics", "DrydenTurbulence", "EstimatorStatistics", "FailureEvent",
    "Feature", "FixHold", "GilbertElliottLoss", "LinkNetwork", "LinkStatistics", "LossProcess",
    "OnboardEstimator", "PositionDelay", "PositionNoise", "PositionOutliers", "RadioLink",
    "RandomStream", "ShapingFilter", "WindField", "WindSource", "build_stages",
    "certify_remaining", "dryden_filter", "export_refusals", "link_generator", "loss_process",
    "planned_removals", "remaining_topology", "stream_generator",
]

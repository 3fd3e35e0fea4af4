"""niswarm.models: the theory core and the CasADi models.

- Theory: LTI systems and N(s) realisations, the exact SNI test, graph Laplacians, the
  paper's Assumptions 1–3 and Lemma 3 (formation weights), the stability certificate
  (continuous and sampled-data) and exact reference solutions of the double-integrator
  network.
- Models: the quadcopter (rigid body + inner loop), the SNI controller and the double
  integrator as FMU-ready specs; the plant catalogue (:func:`plant_spec`).
"""

from ._agent_loop import AgentAxes, quadcopter_agent
from ._assumptions import Assumption, AssumptionReport, AssumptionResult, check_assumptions
from ._base_station import (
    BASE_STATION_NAME,
    FormationCircle,
    FormationConstant,
    FormationPath,
    FormationPiecewise,
    TargetCircle,
    TargetLissajous,
    TargetPath,
    TargetRamp,
    TargetStatic,
    TargetWaypoints,
    base_station_model,
)
from ._certificate import (
    MAX_CERTIFIED_DELAY,
    AgentLoopCheck,
    Certificate,
    GroupStability,
    ModeStability,
    SampledDataCheck,
    certificate,
)
from ._cf_agent import (
    CrazyflieAgentAxes,
    DiscreteAgent,
    crazyflie_agent,
    crazyflie_linearisation,
    discrete_agent_spectral_radius,
)
from ._cf_base_station import (
    attitude_command_limits,
    attitude_setpoint,
    firmware_setpoint,
    hover_acceleration,
    pwm_floor_trim,
)
from ._cf_controller import CONTROLLER_MEMORY_NAMES, SETPOINT_NAMES, STATE_NAMES, controller_reset, controller_tick
from ._cf_controller import ControllerSymbols as CrazyflieControllerSymbols
from ._cf_ekf import CF_EKF_PARAMETERS, CF_EKF_STATES, cf_ekf_inputs, cf_ekf_model, cf_ekf_outputs
from ._cf_firmware import (
    PidGains,
    battery_compensation,
    legacy_mixer,
    lpf2p_apply,
    lpf2p_coefficients,
    motor_thrust_from_voltage,
    pid_update,
    power_cap,
    pwm_duty,
    saturate_int16,
)
from ._cf_params import CrazyflieParams, CrazyflieParamsError, PropellerSet, SetpointInterface
from ._cf_supervisor import SUPERVISOR_STATE_NAMES, SupervisorState
from ._controller import controller_model
from ._crazyflie import (
    CRAZYFLIE_INPUT_NAMES,
    CRAZYFLIE_STATE_NAMES,
    IMU_MEAN_OUTPUT_NAMES,
    FirmwareFunctions,
    crazyflie_model,
    crazyflie_step_function,
    firmware_attitude,
    firmware_functions,
    rotor_speed_for_thrust,
)
from ._crazyflie import TICK as CRAZYFLIE_TICK
from ._decentral_stability import (
    agent_loop_matrix,
    decentralised_loop_matrix,
    decentralised_spectral_radius,
    largest_stable_link_latency,
)
from ._double_integrator import double_integrator_model
from ._formation import FormationCheck, SingularLaplacianError, check_formation_weights, formation_weights
from ._graph import (
    DirectedEdge,
    Laplacians,
    Pin,
    Topology,
    TopologyError,
    UndirectedEdge,
    diagonal_blocks,
    group_indices,
    laplacians,
    remaining_topology,
)
from ._imu_kalman import IMU_KALMAN_INPUTS, IMU_KALMAN_OUTPUTS, ImuKalmanPrediction, imu_kalman_model
from ._inner_loop_design import (
    AxisFigures,
    InnerLoopFigures,
    InnerLoopGains,
    design_inner_loop_gains,
    inner_loop_figures,
    inner_loop_polynomials,
)
from ._linear import LinearModel
from ._lps import (
    LOCODECK_TS_FREQ,
    TDOA2_SLOT,
    TDOA3_INTERVALS,
    TDOA_STD,
    TWR_FILTER_HISTORY,
    TWR_FILTER_THRESHOLD,
    TWR_STD,
    Dop,
    FixStatus,
    Multilateration,
    UwbMode,
    dop,
    lomax_quantile,
    measurement_model,
    multilaterate,
    nlos_transitions,
    ranges,
    slot_of_pair,
    slot_pairs,
    tdoa_differences,
    twr_filter_accepts,
    uwb_input_names,
    uwb_parameters,
)
from ._memo import TheoryMemo, memo_call
from ._ni import NICheckMethod, NICondition, NIFailure, NIReport, check_sni, imaginary_part_margin
from ._plants import (
    ATTITUDE_OUTPUTS,
    COMMAND_INPUTS,
    MOTOR_INPUT,
    POSITION_OUTPUTS,
    SETPOINT_COUNT_INPUT,
    THRUST_OUTPUTS,
    VELOCITY_OUTPUTS,
    WIND_INPUTS,
    PlantKind,
    PlantSpec,
    plant_parameter_problems,
    plant_spec,
)
from ._quad_params import ATTITUDE_POLE, YAW_POLE, QuadcopterParams, QuadcopterParamsError
from ._quadcopter import (
    BANDWIDTH_XY,
    BANDWIDTH_Z,
    RISE_TIME_90,
    RISE_TIME_90_YAW,
    RISE_TIME_90_Z,
    quadcopter_model,
)
from ._reference import ReferenceInputError, ReferenceSolution, continuous_reference, sampled_reference
from ._rk4_limit import RK4_REAL_AXIS_LIMIT, model_jacobian, rk4_amplification, rk4_stability_step
from ._spec import ContinuousModel, DiscreteModel, NoiseStates, StaticModel, Variable
from ._stability import (
    CertificateError,
    SigmaSweep,
    closed_loop_roots,
    delayed_spectral_radius,
    largest_stable_delay,
    largest_stable_step,
    sampled_spectral_radius,
    spectral_radius_map,
    stable_sigma_range,
)
from ._tf import LTIError, StateSpace, TransferFunction, discretise_zoh, realise
from ._tracking import peak, settle_time, tracking_error, worst_agent_error
from ._version import __version__

__all__ = [
    # Loco Positioning (UWB) measurement models
    "LOCODECK_TS_FREQ", "TDOA2_SLOT", "TDOA3_INTERVALS", "TDOA_STD", "TWR_FILTER_HISTORY",
    "TWR_FILTER_THRESHOLD", "TWR_STD", "Dop", "FixStatus", "Multilateration", "UwbMode", "dop",
    "lomax_quantile", "measurement_model", "multilaterate", "nlos_transitions", "ranges",
    "slot_of_pair", "slot_pairs", "tdoa_differences", "twr_filter_accepts", "uwb_input_names",
    "uwb_parameters",
    # theory core
    "__version__", "AgentAxes", "AgentLoopCheck", "quadcopter_agent", "Assumption",
    "AssumptionReport", "AssumptionResult", "Certificate", "MAX_CERTIFIED_DELAY", "agent_loop_matrix",
    "CertificateError", "DirectedEdge", "FormationCheck", "GroupStability", "LTIError",
    "Laplacians", "ModeStability", "NICheckMethod", "NICondition", "NIFailure", "NIReport", "Pin",
    "ReferenceInputError", "ReferenceSolution", "SampledDataCheck", "SigmaSweep",
    "SingularLaplacianError", "StateSpace", "Topology", "TopologyError", "TransferFunction",
    "UndirectedEdge", "certificate", "check_assumptions", "check_formation_weights", "check_sni",
    "closed_loop_roots", "continuous_reference", "diagonal_blocks", "discretise_zoh",
    "formation_weights", "group_indices", "imaginary_part_margin", "laplacians", "remaining_topology",
    "delayed_spectral_radius", "largest_stable_delay", "largest_stable_step", "peak", "realise",
    "sampled_reference", "sampled_spectral_radius", "settle_time", "spectral_radius_map",
    "stable_sigma_range", "tracking_error", "worst_agent_error", "TheoryMemo", "memo_call",
    "decentralised_loop_matrix", "decentralised_spectral_radius", "largest_stable_link_latency",
    # quadcopter plant + inner loop
    "ATTITUDE_POLE", "YAW_POLE", "AxisFigures", "BANDWIDTH_XY", "BANDWIDTH_Z", "InnerLoopFigures", "InnerLoopGains",
    "QuadcopterParams", "QuadcopterParamsError", "RISE_TIME_90", "RISE_TIME_90_YAW",
    "RISE_TIME_90_Z", "design_inner_loop_gains", "inner_loop_figures", "inner_loop_polynomials", "quadcopter_model",
    "RK4_REAL_AXIS_LIMIT", "model_jacobian", "rk4_amplification", "rk4_stability_step",
    # crazyflie plant: the stock firmware (cflib setpoint -> controller_pid -> mixer)
    "CONTROLLER_MEMORY_NAMES", "CRAZYFLIE_INPUT_NAMES", "CRAZYFLIE_STATE_NAMES", "CRAZYFLIE_TICK",
    "IMU_MEAN_OUTPUT_NAMES",
    "SUPERVISOR_STATE_NAMES", "SupervisorState", "CrazyflieControllerSymbols",
    "CrazyflieParams",
    "CrazyflieParamsError", "FirmwareFunctions", "PidGains", "PropellerSet", "SETPOINT_NAMES",
    "STATE_NAMES", "SetpointInterface", "attitude_setpoint", "controller_reset", "controller_tick",
    "crazyflie_model", "firmware_attitude", "firmware_functions", "firmware_setpoint",
    "attitude_command_limits", "hover_acceleration", "pwm_floor_trim", "legacy_mixer", "lpf2p_apply",
    "lpf2p_coefficients",
    "pid_update", "power_cap",
    "battery_compensation", "motor_thrust_from_voltage", "pwm_duty", "rotor_speed_for_thrust", "saturate_int16",
    "CrazyflieAgentAxes", "DiscreteAgent", "crazyflie_agent", "crazyflie_linearisation",
    "discrete_agent_spectral_radius", "crazyflie_step_function",
    # FMU-ready models
    "ContinuousModel", "DiscreteModel", "LinearModel", "NoiseStates", "Variable",
    "controller_model", "double_integrator_model", "imu_kalman_model", "IMU_KALMAN_INPUTS",
    "cf_ekf_model", "cf_ekf_inputs", "cf_ekf_outputs", "CF_EKF_PARAMETERS", "CF_EKF_STATES",
    "IMU_KALMAN_OUTPUTS", "ImuKalmanPrediction",
    # plant catalogue
    "ATTITUDE_OUTPUTS", "COMMAND_INPUTS", "MOTOR_INPUT", "POSITION_OUTPUTS", "SETPOINT_COUNT_INPUT",
    "PlantKind", "PlantSpec",
    "THRUST_OUTPUTS", "VELOCITY_OUTPUTS", "WIND_INPUTS", "plant_parameter_problems", "plant_spec",
    # base station
    "BASE_STATION_NAME", "FormationCircle", "FormationConstant", "FormationPath",
    "FormationPiecewise", "StaticModel", "TargetCircle", "TargetLissajous", "TargetPath",
    "TargetRamp", "TargetStatic", "TargetWaypoints", "base_station_model",
]

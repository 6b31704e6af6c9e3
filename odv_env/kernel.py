"""The vehicle's equations: one numba kernel that advances the closed loop by whole control periods.

Everything physical and every controller lives here, once: the wheel movement routine (inverse
kinematics, shortest-turn steering, desaturation), the wheel PID loops, the slip-force rigid-body
dynamics and the paper's outer PI loop with its feedforward summing point (Fig. 4). The whole-pass
simulator, the batched simulator and the step-by-step interface all call `advance`, so stepping
through a pass gives bit-for-bit the numbers of the whole pass.

Timeline of control period k (t_k = k * dt):
  1. measure the pose: true pose + noise[k];
  2. error e_k = r_k - y_k (orientation wrapped to (-pi, pi]);
  3. PI: I_k = I_{k-1} + e_k * dt, u_fb_k = kp * e_k + ki * I_k (per axis); with anti-windup, the
     period's integration is undone when step 5 had to desaturate the wheels;
  4. command v_k = u_fb_k + u_ff_k (+ r_dot_k with the computed-torque feedforward), inertial frame;
  5. rotate to the body frame with the measured orientation, then the wheel movement routine gives
     every wheel's steering angle and rim speed set-point;
  6. `substeps` physics sub-steps (semi-implicit Euler) with the wheel PID loops at that rate.
Row k of every output holds the signals of period k (the true pose at t_k, before step 6), and
`out_saturation[k]` says which actuator limits period k met (bit flags `SAT_*`: the wheel movement
routine desaturated the command, a drive motor's force saturated, a tyre force reached its friction
circle, in any wheel and any sub-step): the samples where more feedforward cannot buy more motion.

Parameters travel as one flat float64 vector (indices `P_*`), built by `pack_params`.

Developers: numba caches compiled code per source file, and `odv_env/envs/zpath.py` calls
`advance` from its own cached jitted step, so after editing this file remove the stale caches
(`find odv_env -name '*.nb[ic]' -delete`); the step-equals-whole-pass tests catch a stale one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .params import SimConfig

# Indices into the flat parameter vector.
P_DT = 0
P_SUBSTEPS = 1
P_MASS = 2
P_INERTIA = 3
P_FRICTION_FORCE_MAX = 4
P_SLIP_STIFFNESS = 5
P_DRIVE_MASS = 6
P_DRIVE_FORCE_MAX = 7
P_ROLLING_DAMPING = 8
P_WHEEL_SPEED_MAX = 9
P_STEER_INERTIA = 10
P_STEER_DAMPING = 11
P_STEER_TORQUE_MAX = 12
P_STEER_RATE_MAX = 13
P_STEER_KP = 14
P_STEER_KI = 15
P_STEER_KD = 16
P_DRIVE_KP = 17
P_DRIVE_KI = 18
P_DRIVE_KD = 19
P_COSINE_SCALING = 20
P_ZERO_SPEED = 21
P_OUTER_KP = 22  # three entries: x, y, theta
P_OUTER_KI = 25  # three entries
P_COMPUTED_TORQUE_FF = 28
P_ANTI_WINDUP = 29
N_PARAMS = 30

# Columns of the per-wheel state.
W_ANGLE = 0
W_ANGLE_RATE = 1
W_SPEED = 2
W_STEER_INTEGRAL = 3
W_DRIVE_INTEGRAL = 4
W_ANGLE_REF = 5
W_SPEED_REF = 6
W_SPEED_PREV = 7
W_COS_REF = 8  # cos and sin of W_ANGLE_REF
W_SIN_REF = 9
W_COS = 10  # cos and sin of W_ANGLE, rotated with it every sub-step
W_SIN = 11
N_WHEEL_STATE = 12

# Bit flags of the per-period saturation output.
SAT_WHEEL_SPEED = 1  # the wheel movement routine scaled the twist down to the wheel speed limit
SAT_DRIVE_FORCE = 2  # a drive motor's force saturated
SAT_FRICTION = 4  # a tyre force reached its friction circle

# Entries of the chassis state: inertial pose and inertial velocity.
B_X, B_Y, B_THETA, B_VX, B_VY, B_OMEGA = range(6)
N_BODY_STATE = 6


def initial_wheel_state(n_wheels: int) -> np.ndarray:
    """Wheels at rest pointing forward, loops empty."""
    wheel = np.zeros((n_wheels, N_WHEEL_STATE))
    wheel[:, W_COS_REF] = 1.0
    wheel[:, W_COS] = 1.0
    return wheel


def pack_params(config: SimConfig, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Flatten a `SimConfig` into the kernel's parameter vector and wheel-position array."""
    v, w, o = config.vehicle, config.wheels, config.outer
    p = np.zeros(N_PARAMS)
    p[P_DT] = dt
    p[P_SUBSTEPS] = config.substeps
    p[P_MASS] = v.mass_kg
    p[P_INERTIA] = v.yaw_inertia_kg_m2
    # Static load shared evenly by the wheels; each wheel's force saturates on its friction circle.
    p[P_FRICTION_FORCE_MAX] = v.friction_coefficient * v.mass_kg * v.gravity_m_s2 / v.n_wheels
    p[P_SLIP_STIFFNESS] = v.slip_stiffness_n_per_m_s
    p[P_DRIVE_MASS] = v.drive_mass_kg
    p[P_DRIVE_FORCE_MAX] = v.drive_force_max_n
    p[P_ROLLING_DAMPING] = v.rolling_damping_n_per_m_s
    p[P_WHEEL_SPEED_MAX] = v.wheel_speed_max_m_s
    p[P_STEER_INERTIA] = v.steer_inertia_kg_m2
    p[P_STEER_DAMPING] = v.steer_damping_n_m_s
    p[P_STEER_TORQUE_MAX] = v.steer_torque_max_n_m
    p[P_STEER_RATE_MAX] = v.steer_rate_max_rad_s
    p[P_STEER_KP] = w.steer_kp_n_m_per_rad
    p[P_STEER_KI] = w.steer_ki_n_m_per_rad_s
    p[P_STEER_KD] = w.steer_kd_n_m_s_per_rad
    p[P_DRIVE_KP] = w.drive_kp_n_per_m_s
    p[P_DRIVE_KI] = w.drive_ki_n_per_m
    p[P_DRIVE_KD] = w.drive_kd_n_s2_per_m
    p[P_COSINE_SCALING] = 1.0 if w.cosine_scaling else 0.0
    p[P_ZERO_SPEED] = w.zero_speed_m_s
    p[P_OUTER_KP:P_OUTER_KP + 3] = o.kp_per_s
    p[P_OUTER_KI:P_OUTER_KI + 3] = o.ki_per_s2
    p[P_COMPUTED_TORQUE_FF] = 1.0 if o.computed_torque_ff else 0.0
    p[P_ANTI_WINDUP] = 1.0 if o.anti_windup else 0.0
    return p, np.asarray(v.wheel_positions_m, dtype=np.float64)


@njit(cache=True)
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@njit(cache=True)
def wheel_movement(vbx, vby, omega, wheel_pos, speed_max, zero_speed, angle_ref, speed_ref, cos_ref, sin_ref):
    """Body twist -> each wheel's steering angle and rim speed set-point (in place).

    Inverse kinematics of a rigid body: wheel i at (a_i, b_i) must move at (vbx - omega*b_i,
    vby + omega*a_i). If any wheel would exceed `speed_max`, the whole twist is scaled down (every
    wheel by the same factor), so the direction of motion is kept. The steering target is the
    equivalent angle nearest the previous one: past 90 degrees the wheel flips by 180 degrees and
    reverses its speed (shortest turn). Below `zero_speed` a wheel keeps its previous angle.
    `angle_ref`, `cos_ref`, `sin_ref` hold the previous angle and its cosine and sine on entry.
    Returns the desaturation factor (1.0 when no wheel saturates).
    """
    n = wheel_pos.shape[0]
    largest2 = 0.0
    for i in range(n):
        wx = vbx - omega * wheel_pos[i, 1]
        wy = vby + omega * wheel_pos[i, 0]
        largest2 = max(largest2, wx * wx + wy * wy)
    scale = 1.0
    if largest2 > speed_max * speed_max:
        scale = speed_max / math.sqrt(largest2)
    for i in range(n):
        wx = scale * (vbx - omega * wheel_pos[i, 1])
        wy = scale * (vby + omega * wheel_pos[i, 0])
        speed = math.sqrt(wx * wx + wy * wy)
        if speed < zero_speed:
            speed_ref[i] = 0.0
            continue
        # The turn from the previous target, from the dot and cross products with its (cos, sin):
        # past 90 degrees (dot < 0) the wheel flips, so the turn stays within +-90 degrees.
        direction = 1.0 if cos_ref[i] * wx + sin_ref[i] * wy >= 0.0 else -1.0
        ux = direction * wx / speed  # where the (possibly flipped) wheel points
        uy = direction * wy / speed
        angle_ref[i] += math.atan2(cos_ref[i] * uy - sin_ref[i] * ux, cos_ref[i] * ux + sin_ref[i] * uy)
        speed_ref[i] = direction * speed
        cos_ref[i] = ux
        sin_ref[i] = uy
    return scale


@njit(cache=True)
def _physics_substep(h, p, wheel_pos, body, wheel):
    """Wheel PID loops, slip forces and rigid-body motion over one sub-step of length h.

    Returns the saturation flags (`SAT_DRIVE_FORCE`, `SAT_FRICTION`) the sub-step met.
    """
    flags = 0
    c = math.cos(body[B_THETA])
    s = math.sin(body[B_THETA])
    # Chassis velocity in the body frame (the "pseudo-Euler" rotation).
    vbx = c * body[B_VX] + s * body[B_VY]
    vby = -s * body[B_VX] + c * body[B_VY]
    omega = body[B_OMEGA]
    fx_body = 0.0
    fy_body = 0.0
    torque = 0.0
    force_cap = p[P_FRICTION_FORCE_MAX]
    inv_h = 1.0 / h  # divisions hoisted out of the wheel loop
    h_per_drive_mass = h / p[P_DRIVE_MASS]
    h_per_steer_inertia = h / p[P_STEER_INERTIA]
    for i in range(wheel_pos.shape[0]):
        a = wheel_pos[i, 0]
        b = wheel_pos[i, 1]
        angle = wheel[i, W_ANGLE]
        ca = wheel[i, W_COS]
        sa = wheel[i, W_SIN]
        speed = wheel[i, W_SPEED]

        # Steering PID (derivative on the measured rate, so set-point steps give no kick).
        steer_err = wheel[i, W_ANGLE_REF] - angle
        steer_torque = (p[P_STEER_KP] * steer_err + p[P_STEER_KI] * wheel[i, W_STEER_INTEGRAL]
                        - p[P_STEER_KD] * wheel[i, W_ANGLE_RATE])
        if abs(steer_torque) < p[P_STEER_TORQUE_MAX]:
            wheel[i, W_STEER_INTEGRAL] += steer_err * h  # conditional integration: no wind-up
        else:
            steer_torque = math.copysign(p[P_STEER_TORQUE_MAX], steer_torque)

        # Drive PID on rim speed; the set-point is scaled by cos(steering error) when enabled
        # (cos(ref - angle) from the reference's cosine and sine, computed once per period).
        speed_cmd = wheel[i, W_SPEED_REF]
        if p[P_COSINE_SCALING] > 0.0:
            speed_cmd *= max(wheel[i, W_COS_REF] * ca + wheel[i, W_SIN_REF] * sa, 0.0)
        drive_err = speed_cmd - speed
        accel = (speed - wheel[i, W_SPEED_PREV]) * inv_h
        drive_force = (p[P_DRIVE_KP] * drive_err + p[P_DRIVE_KI] * wheel[i, W_DRIVE_INTEGRAL]
                       - p[P_DRIVE_KD] * accel)
        if abs(drive_force) < p[P_DRIVE_FORCE_MAX]:
            wheel[i, W_DRIVE_INTEGRAL] += drive_err * h
        else:
            drive_force = math.copysign(p[P_DRIVE_FORCE_MAX], drive_force)
            flags |= SAT_DRIVE_FORCE

        # Slip between the wheel's rim velocity and its contact point's velocity, friction-limited.
        slip_x = speed * ca - (vbx - omega * b)
        slip_y = speed * sa - (vby + omega * a)
        gx = p[P_SLIP_STIFFNESS] * slip_x
        gy = p[P_SLIP_STIFFNESS] * slip_y
        g2 = gx * gx + gy * gy
        if g2 > force_cap * force_cap:
            shrink = force_cap / math.sqrt(g2)
            gx *= shrink
            gy *= shrink
            flags |= SAT_FRICTION
        fx_body += gx
        fy_body += gy
        torque += a * gy - b * gx

        # Wheel states: semi-implicit Euler (rates first, then angles).
        rolling_reaction = gx * ca + gy * sa
        wheel[i, W_SPEED_PREV] = speed
        wheel[i, W_SPEED] = speed + h_per_drive_mass * (drive_force - rolling_reaction
                                                        - p[P_ROLLING_DAMPING] * speed)
        rate = wheel[i, W_ANGLE_RATE] + h_per_steer_inertia * (steer_torque
                                                               - p[P_STEER_DAMPING] * wheel[i, W_ANGLE_RATE])
        rate_max = p[P_STEER_RATE_MAX]
        rate = min(max(rate, -rate_max), rate_max)
        wheel[i, W_ANGLE_RATE] = rate
        wheel[i, W_ANGLE] = angle + h * rate
        # Rotate (cos, sin) of the angle by the sub-step's turn d (|d| <= rate_max * h, ~0.01 rad):
        # the Taylor series below are exact to rounding there and much cheaper than cos and sin.
        d = h * rate
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
        wheel[i, W_COS] = ca * cd - sa * sd
        wheel[i, W_SIN] = sa * cd + ca * sd

    # Rigid body: forces back to the inertial frame.
    body[B_VX] += h * (c * fx_body - s * fy_body) / p[P_MASS]
    body[B_VY] += h * (s * fx_body + c * fy_body) / p[P_MASS]
    body[B_OMEGA] += h * torque / p[P_INERTIA]
    body[B_X] += h * body[B_VX]
    body[B_Y] += h * body[B_VY]
    body[B_THETA] += h * body[B_OMEGA]
    return flags


@njit(cache=True, nogil=True)  # nogil: passes of different paths run in parallel threads
def advance(k0, k1, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
            out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation):
    """Run control periods k0 .. k1-1 of a pass, updating the state arrays in place.

    ref_pose, ref_vel, u_ff, noise: (n, 3) inputs; body (6,), wheel (n_wheels, N_WHEEL_STATE), pi_integral (3,):
    the state, carried between calls; out_*: (n, 3) or (n, n_wheels) outputs, row k written at period k;
    out_saturation (n,) uint8: the `SAT_*` flags of period k.
    """
    dt = p[P_DT]
    substeps = int(p[P_SUBSTEPS])
    h = dt / substeps
    n_wheels = wheel_pos.shape[0]
    angle_ref = np.empty(n_wheels)
    speed_ref = np.empty(n_wheels)
    cos_ref = np.empty(n_wheels)
    sin_ref = np.empty(n_wheels)
    error = np.empty(3)
    command = np.empty(3)
    for k in range(k0, k1):
        for j in range(3):
            out_true[k, j] = body[j]
            out_meas[k, j] = body[j] + noise[k, j]
            error[j] = ref_pose[k, j] - out_meas[k, j]
        error[2] = wrap_angle(error[2])
        for j in range(3):
            pi_integral[j] += error[j] * dt
            u_fb = p[P_OUTER_KP + j] * error[j] + p[P_OUTER_KI + j] * pi_integral[j]
            out_error[k, j] = error[j]
            out_u_fb[k, j] = u_fb
            command[j] = u_fb + u_ff[k, j] + p[P_COMPUTED_TORQUE_FF] * ref_vel[k, j]
            out_command[k, j] = command[j]
        # Inertial command -> body frame with the measured orientation.
        c = math.cos(out_meas[k, 2])
        s = math.sin(out_meas[k, 2])
        for i in range(n_wheels):
            angle_ref[i] = wheel[i, W_ANGLE_REF]
            cos_ref[i] = wheel[i, W_COS_REF]
            sin_ref[i] = wheel[i, W_SIN_REF]
        scale = wheel_movement(c * command[0] + s * command[1], -s * command[0] + c * command[1], command[2],
                               wheel_pos, p[P_WHEEL_SPEED_MAX], p[P_ZERO_SPEED], angle_ref, speed_ref,
                               cos_ref, sin_ref)
        flags = SAT_WHEEL_SPEED if scale < 1.0 else 0
        if scale < 1.0 and p[P_ANTI_WINDUP] > 0.0:
            for j in range(3):  # the wheels cannot follow: do not keep this period's integration
                pi_integral[j] -= error[j] * dt
        for i in range(n_wheels):
            wheel[i, W_ANGLE_REF] = angle_ref[i]
            wheel[i, W_COS_REF] = cos_ref[i]
            wheel[i, W_SIN_REF] = sin_ref[i]
            wheel[i, W_SPEED_REF] = speed_ref[i]
            out_angle[k, i] = wheel[i, W_ANGLE]
            # Keep the rotated (cos, sin) pair on the unit circle (rounding would drift it slowly).
            norm = 1.0 / math.sqrt(wheel[i, W_COS] ** 2 + wheel[i, W_SIN] ** 2)
            wheel[i, W_COS] *= norm
            wheel[i, W_SIN] *= norm
            out_speed[k, i] = wheel[i, W_SPEED]
        for _ in range(substeps):
            flags |= _physics_substep(h, p, wheel_pos, body, wheel)
        out_saturation[k] = flags


@njit(cache=True, parallel=True)
def advance_batch(ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
                  out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation):
    """Whole passes for a batch (leading axis b on every array but the reference), in parallel."""
    n = ref_pose.shape[0]
    for b in prange(u_ff.shape[0]):
        advance(0, n, ref_pose, ref_vel, u_ff[b], noise[b], p[b], wheel_pos[b], body[b], wheel[b],
                pi_integral[b], out_true[b], out_meas[b], out_error[b], out_u_fb[b], out_command[b],
                out_angle[b], out_speed[b], out_saturation[b])

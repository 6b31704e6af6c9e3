"""The vehicle's equations: one numba kernel that advances the closed loop by whole control periods.

Everything physical and every controller lives here, once: the wheel movement routine (inverse
kinematics, shortest-turn steering, desaturation), the sampled wheel PID loops, the motors'
torque-speed limits, the tyres (slip forces on the friction ellipse with load transfer, scrub
torque), the rigid-body dynamics of the chassis and its steering assemblies, and the paper's outer
PI loop with its feedforward summing point (Fig. 4). The whole-pass simulator, the batched simulator
and the step-by-step interface all call `run_periods`, so stepping through a pass gives bit-for-bit the
numbers of the whole pass.

Timeline of control period k (t_k = k * dt):
  1. measure the pose: true pose + noise[k];
  2. error e_k = r_k - y_k (orientation wrapped to (-pi, pi]);
  3. PI: I_k = I_{k-1} + e_k * dt, u_fb_k = kp * e_k + ki * I_k (per axis); with anti-windup, the
     period's integration is undone when step 5 had to desaturate the wheels;
  4. command v_k = u_fb_k + u_ff_k (+ r_dot_k with the computed-torque feedforward), inertial frame;
  5. rotate to the body frame with the measured orientation, then the wheel movement routine gives
     every wheel's steering angle and rim speed set-point;
  6. `loops` wheel-loop periods (the wheel PID loops' sampling rate): each samples every wheel's
     encoders, sets its steering torque and drive force commands (held over the loop period), and
     runs `substeps / loops` physics sub-steps (semi-implicit Euler) in which each motor gives its
     command within its torque-speed limits.
Row k of every output holds the signals of period k (the true pose at t_k, before step 6), and
`out_saturation[k]` says which actuator limits period k met (bit flags `SAT_*`, in any wheel and any
sub-step): the wheel movement routine desaturated the command, a drive motor's command exceeded
what its torque-speed line gives at its speed, a tyre force reached its friction ellipse -- the
samples where more feedforward cannot buy more motion.

The mechanics of one sub-step (body frame x forward, y left; wheel i at (a_i, b_i)):
  * contact point velocity (vx - omega b_i, vy + omega a_i), resolved along the wheel (v_long) and
    across it (v_lat); regularised speed D = max(|rim speed u|, |v_long|, tyre_low_speed);
  * tyre forces in the wheel frame: F_long = C_kappa (u - v_long) / D (slip ratio),
    F_lat = -C_alpha v_lat / D (slip angle), scaled together onto the friction ellipse
    (F_long / (mu F_z))^2 + (F_lat / (r mu F_z))^2 <= 1 when outside it;
  * wheel load F_z,i = static load + static load transfer from the last sub-step's body-frame
    acceleration (quasi-steady; `odv_env.params.load_transfer_coefficients`), never below 0;
  * scrub torque on the steering assembly: -C_phi psi_dot / D, psi_dot = omega + steering rate
    (the wheel's yaw rate over ground), capped at the bore torque (2/3) mu F_z a_contact;
  * motors: torque = command clipped to [-T (min(1, 1 + s/s0)), T min(1, 1 - s/s0)] at speed s,
    stall torque T, no-load speed s0 (the steering motor at the steering rate relative to the
    chassis, the drive motor at the rim speed);
  * chassis: m dv/dt = sum of tyre forces; J_c d(omega)/dt = sum of the forces' moments minus the
    steering motors' (and steering friction's) torques, which react on the chassis; each steering
    assembly: I_s d(omega + rate)/dt = motor torque - steering friction + scrub torque. With no
    ground forces the total angular momentum J_c omega + I_s sum(omega + rate_i) is conserved
    exactly by the discrete update too (the assemblies' rates are updated with the chassis'
    change of yaw rate subtracted). J_c = J - n I_s: `yaw_inertia_kg_m2` is the whole vehicle's;
  * rim: m_drive du/dt = drive force - F_long - rolling damping * u.

Parameters travel as one flat float64 vector (indices `P_*`, then three entries per wheel from
`P_WHEEL_LOADS`), built by `pack_params`; the layout of it and of the states is `odv_env.kernel_layout`.

Developers: numba caches compiled code per source file, and `odv_env/envs/zpath.py` calls
`run_periods` from its own cached jitted step, so after editing this file remove the stale caches
(`find odv_env -name '*.nb[ic]' -delete`); the step-equals-whole-pass tests catch a stale one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernel_layout import (  # noqa: F401  (the layout, re-exported: kernel.SAT_*, kernel.pack_params, ...)
    P_DT, P_SUBSTEPS, P_LOOPS, P_MASS, P_CHASSIS_INERTIA, P_FRICTION, P_INV_LATERAL_RATIO2, P_LONG_STIFFNESS,
    P_CORNERING_STIFFNESS, P_TYRE_LOW_SPEED, P_TURN_SLIP_STIFFNESS, P_BORE_ARM, P_DRIVE_MASS,
    P_DRIVE_FORCE_MAX, P_DRIVE_SLOPE, P_ROLLING_DAMPING, P_WHEEL_SPEED_MAX, P_STEER_INERTIA, P_STEER_DAMPING,
    P_STEER_TORQUE_MAX, P_STEER_SLOPE, P_STEER_KP, P_STEER_KI, P_STEER_KD, P_DRIVE_KP, P_DRIVE_KI, P_DRIVE_KD,
    P_COSINE_SCALING, P_ZERO_SPEED, P_OUTER_KP, P_OUTER_KI, P_COMPUTED_TORQUE_FF, P_ANTI_WINDUP,
    P_WHEEL_LOADS, N_PARAMS, W_ANGLE, W_ANGLE_RATE, W_SPEED, W_STEER_INTEGRAL, W_DRIVE_INTEGRAL, W_ANGLE_REF,
    W_SPEED_REF, W_SPEED_PREV, W_COS_REF, W_SIN_REF, W_COS, W_SIN, W_STEER_CMD, W_DRIVE_CMD, W_HEADING,
    W_YAW_RATE, W_COS_HEADING, W_SIN_HEADING, N_WHEEL_STATE, SAT_WHEEL_SPEED, SAT_DRIVE_FORCE, SAT_FRICTION,
    B_X, B_Y, B_THETA, B_VX, B_VY, B_OMEGA, B_AX, B_AY, B_COS, B_SIN, N_BODY_STATE, initial_wheel_state,
    wheel_loops_per_period, pack_params,
)

_JIT = dict(cache=True, error_model="numpy", fastmath={"contract"})
"""numba options of every kernel function: no Python zero-division checks (no division here can
meet a zero: every divisor is a positive parameter or bounded below), and fused multiply-adds
(`contract` only: no reassociation, so the same code gives the same numbers wherever it is called
from, stepped or whole; 14 % faster)."""

@njit(**_JIT)
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@njit(**_JIT)
def motor_limits(stall: float, slope: float, speed: float) -> tuple[float, float]:
    """(lowest, highest) torque of a motor with a linear torque-speed line, at this speed.

    Driving, the largest torque falls linearly from the stall value at rest to zero at the no-load
    speed stall / slope (a DC motor at its supply voltage: torque = T (1 - s / s0)); braking, it is
    capped at the stall value (the drive's current limit). Symmetric in the direction of rotation:
    [-T min(1, 1 + s/s0), T min(1, 1 - s/s0)].
    """
    fall = slope * speed
    return max(-stall, -stall - fall), min(stall, stall - fall)


@njit(**_JIT)
def _turn(cross, dot):
    """atan2(cross, dot) for dot >= 0 (a turn within +-90 degrees): for a small turn, |tan| < 0.1
    (most periods: the set-point moves by well under 6 degrees), the odd series of atan to t^15,
    exact to rounding and several times cheaper than atan2."""
    if abs(cross) < 0.1 * dot:
        t = cross / dot
        t2 = t * t
        return t * (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 * (
            1.0 / 9.0 - t2 * (1.0 / 11.0 - t2 * (1.0 / 13.0 - t2 / 15.0)))))))
    return math.atan2(cross, dot)


@njit(**_JIT)
def wheel_movement(vbx, vby, omega, wheel_pos, speed_max, zero_speed, angle_ref, speed_ref, cos_ref, sin_ref):
    """Body twist -> each wheel's steering angle and rim speed set-point (in place).

    Inverse kinematics of a rigid body: wheel i at (a_i, b_i) must move at (vbx - omega*b_i,
    vby + omega*a_i). If any wheel would exceed `speed_max`, the whole twist is scaled down (every
    wheel by the same factor), so the direction of motion is kept. The steering target is the
    equivalent angle nearest the previous one: past 90 degrees the wheel flips by 180 degrees and
    reverses its speed (shortest turn). Below `zero_speed` a wheel keeps its previous angle and its
    speed is the commanded velocity's component along it.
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
            # Too slow to be worth steering for (mostly sensor noise at rest): keep the angle and
            # drive at the command's projection onto the wheel's direction.
            speed_ref[i] = cos_ref[i] * wx + sin_ref[i] * wy
            continue
        # The turn from the previous target, from the dot and cross products with its (cos, sin):
        # past 90 degrees (dot < 0) the wheel flips, so the turn stays within +-90 degrees.
        direction = 1.0 if cos_ref[i] * wx + sin_ref[i] * wy >= 0.0 else -1.0
        ux = direction * wx / speed  # where the (possibly flipped) wheel points
        uy = direction * wy / speed
        angle_ref[i] += _turn(cos_ref[i] * uy - sin_ref[i] * ux, cos_ref[i] * ux + sin_ref[i] * uy)
        speed_ref[i] = direction * speed
        cos_ref[i] = ux
        sin_ref[i] = uy
    return scale


@njit(**_JIT)
def _rotation(d):
    """cos and sin of a small turn d [rad]: for |d| < 0.05 (a sub-step's turn of a wheel or of the
    chassis is ~0.02 rad at most) these Taylor series are exact to rounding and much cheaper."""
    if abs(d) < 0.05:
        d2 = d * d
        return (1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0)),
                d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0))))
    return math.cos(d), math.sin(d)


@njit(**_JIT)
def _wheel_loops(p, body, wheel, t_loop):
    """One sample of every wheel's PID loops: encoder readings in, motor commands held until the next.

    Steering: PID on the angle relative to the chassis, derivative on the measured rate (so
    set-point steps give no kick). Drive: PID on the rim speed; the set-point is scaled by
    cos(steering error) when enabled. Both integrate only while their command lies within what
    the motor gives at its present speed (conditional integration: no wind-up).
    """
    inv_t = 1.0 / t_loop
    c = body[B_COS]
    s = body[B_SIN]
    theta = body[B_THETA]
    omega = body[B_OMEGA]
    steer_stall = p[P_STEER_TORQUE_MAX]
    steer_slope = p[P_STEER_SLOPE]
    drive_stall = p[P_DRIVE_FORCE_MAX]
    drive_slope = p[P_DRIVE_SLOPE]
    for i in range(wheel.shape[0]):
        rate = wheel[i, W_YAW_RATE] - omega
        steer_err = wheel[i, W_ANGLE_REF] - (wheel[i, W_HEADING] - theta)
        torque = p[P_STEER_KP] * steer_err + p[P_STEER_KI] * wheel[i, W_STEER_INTEGRAL] - p[P_STEER_KD] * rate
        lo, hi = motor_limits(steer_stall, steer_slope, rate)
        if lo < torque < hi:
            wheel[i, W_STEER_INTEGRAL] += steer_err * t_loop
        wheel[i, W_STEER_CMD] = torque

        speed = wheel[i, W_SPEED]
        speed_cmd = wheel[i, W_SPEED_REF]
        if p[P_COSINE_SCALING] > 0.0:
            cb = wheel[i, W_COS_HEADING]
            sb = wheel[i, W_SIN_HEADING]
            # cos(ref - angle), the angle's cosine and sine from the heading's and theta's
            speed_cmd *= max(wheel[i, W_COS_REF] * (cb * c + sb * s) + wheel[i, W_SIN_REF] * (sb * c - cb * s), 0.0)
        drive_err = speed_cmd - speed
        accel = (speed - wheel[i, W_SPEED_PREV]) * inv_t
        force = p[P_DRIVE_KP] * drive_err + p[P_DRIVE_KI] * wheel[i, W_DRIVE_INTEGRAL] - p[P_DRIVE_KD] * accel
        lo, hi = motor_limits(drive_stall, drive_slope, speed)
        if lo < force < hi:
            wheel[i, W_DRIVE_INTEGRAL] += drive_err * t_loop
        wheel[i, W_DRIVE_CMD] = force
        wheel[i, W_SPEED_PREV] = speed


@njit(**_JIT)
def _physics_substep(h, p, wheel_pos, body, wheel):
    """Motors, tyres and the rigid-body motion of chassis and steering assemblies over one sub-step h.

    Semi-implicit Euler: forces from the present state, then rates, then angles and positions
    with the trapezoidal rule on the old and new rates. Returns the saturation flags
    (`SAT_DRIVE_FORCE`, `SAT_FRICTION`) the sub-step met.
    """
    flags = 0
    c = body[B_COS]
    s = body[B_SIN]
    # Chassis velocity in the body frame (the "pseudo-Euler" rotation).
    vbx = c * body[B_VX] + s * body[B_VY]
    vby = -s * body[B_VX] + c * body[B_VY]
    omega = body[B_OMEGA]
    ax = body[B_AX]
    ay = body[B_AY]
    fx_body = 0.0
    fy_body = 0.0
    ground_torque = 0.0  # moments of the tyre forces about the centre of mass
    steer_reaction = 0.0  # the torques the steering motors and their friction put on the assemblies
    mu = p[P_FRICTION]
    inv_ratio2 = p[P_INV_LATERAL_RATIO2]
    c_long = p[P_LONG_STIFFNESS]
    c_lat = p[P_CORNERING_STIFFNESS]
    c_turn = p[P_TURN_SLIP_STIFFNESS]
    low_speed = p[P_TYRE_LOW_SPEED]
    bore_arm = p[P_BORE_ARM]
    steer_stall = p[P_STEER_TORQUE_MAX]
    steer_slope = p[P_STEER_SLOPE]
    steer_damping = p[P_STEER_DAMPING]
    drive_stall = p[P_DRIVE_FORCE_MAX]
    drive_slope = p[P_DRIVE_SLOPE]
    rolling = p[P_ROLLING_DAMPING]
    h_per_drive_mass = h / p[P_DRIVE_MASS]  # divisions hoisted out of the wheel loop
    h_per_steer_inertia = h / p[P_STEER_INERTIA]
    for i in range(wheel_pos.shape[0]):
        a = wheel_pos[i, 0]
        b = wheel_pos[i, 1]
        cb = wheel[i, W_COS_HEADING]
        sb = wheel[i, W_SIN_HEADING]
        ca = cb * c + sb * s  # cos and sin of the steering angle, heading - theta
        sa = sb * c - cb * s
        speed = wheel[i, W_SPEED]
        yaw_rate = wheel[i, W_YAW_RATE]
        rate = yaw_rate - omega  # the steering motor's speed

        # Motors: the held commands, within each motor's torque-speed limits at its present speed.
        lo, hi = motor_limits(steer_stall, steer_slope, rate)
        steer_torque = min(max(wheel[i, W_STEER_CMD], lo), hi) - steer_damping * rate
        lo, hi = motor_limits(drive_stall, drive_slope, speed)
        drive_force = wheel[i, W_DRIVE_CMD]
        if drive_force > hi:
            drive_force = hi
            flags |= SAT_DRIVE_FORCE
        elif drive_force < lo:
            drive_force = lo
            flags |= SAT_DRIVE_FORCE

        # Tyre: slip ratio and slip angle over the regularised speed, then the friction ellipse.
        vcx = vbx - omega * b
        vcy = vby + omega * a
        v_long = ca * vcx + sa * vcy
        v_lat = ca * vcy - sa * vcx
        inv_d = 1.0 / max(abs(speed), abs(v_long), low_speed)
        f_long = c_long * (speed - v_long) * inv_d
        f_lat = -c_lat * v_lat * inv_d
        load = max(p[P_WHEEL_LOADS + 3 * i] + p[P_WHEEL_LOADS + 3 * i + 1] * ax + p[P_WHEEL_LOADS + 3 * i + 2] * ay,
                   0.0)
        cap = mu * load
        e2 = f_long * f_long + f_lat * f_lat * inv_ratio2
        if e2 > cap * cap:
            shrink = cap / math.sqrt(e2)
            f_long *= shrink
            f_lat *= shrink
            flags |= SAT_FRICTION
        # Scrub torque of the turning wheel, capped at the bore torque of a wheel turned in place.
        bore = bore_arm * cap
        scrub = min(max(-c_turn * yaw_rate * inv_d, -bore), bore)

        gx = ca * f_long - sa * f_lat  # tyre force in the body frame
        gy = sa * f_long + ca * f_lat
        fx_body += gx
        fy_body += gy
        ground_torque += a * gy - b * gx
        steer_reaction += steer_torque

        wheel[i, W_SPEED] = speed + h_per_drive_mass * (drive_force - f_long - rolling * speed)
        # The assembly turns by its own torques: motor and friction (reacted on the chassis below)
        # and the ground's scrub torque.
        new_yaw_rate = yaw_rate + h_per_steer_inertia * (steer_torque + scrub)
        wheel[i, W_YAW_RATE] = new_yaw_rate
        d = 0.5 * h * (yaw_rate + new_yaw_rate)
        wheel[i, W_HEADING] += d
        cd, sd = _rotation(d)
        wheel[i, W_COS_HEADING] = cb * cd - sb * sd
        wheel[i, W_SIN_HEADING] = sb * cd + cb * sd

    # Rigid body: forces back to the inertial frame; the steering motors react on the chassis.
    inv_mass = 1.0 / p[P_MASS]
    vx0 = body[B_VX]
    vy0 = body[B_VY]
    body[B_VX] += h * (c * fx_body - s * fy_body) * inv_mass
    body[B_VY] += h * (s * fx_body + c * fy_body) * inv_mass
    d_omega = h * (ground_torque - steer_reaction) / p[P_CHASSIS_INERTIA]
    body[B_OMEGA] = omega + d_omega
    body[B_X] += 0.5 * h * (vx0 + body[B_VX])
    body[B_Y] += 0.5 * h * (vy0 + body[B_VY])
    turn = h * (omega + 0.5 * d_omega)
    body[B_THETA] += turn
    ct, st = _rotation(turn)
    body[B_COS] = c * ct - s * st
    body[B_SIN] = s * ct + c * st
    body[B_AX] = fx_body * inv_mass
    body[B_AY] = fy_body * inv_mass
    return flags


@njit(nogil=True, **_JIT)  # nogil: passes of different paths run in parallel threads
def run_periods(k0, k1, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
            out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation):
    """Run control periods k0 .. k1-1 of a pass, updating the state arrays in place.

    ref_pose, ref_vel, u_ff, noise: (n, 3) inputs; body (N_BODY_STATE,), wheel (n_wheels, N_WHEEL_STATE),
    pi_integral (3,): the state, carried between calls; out_*: (n, 3) or (n, n_wheels) outputs, row k
    written at period k; out_saturation (n,) uint8: the `SAT_*` flags of period k.
    """
    dt = p[P_DT]
    substeps = int(p[P_SUBSTEPS])
    loops = int(p[P_LOOPS])
    per_loop = substeps // loops
    h = dt / substeps
    t_loop = dt / loops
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
            out_angle[k, i] = wheel[i, W_HEADING] - body[B_THETA]
            out_speed[k, i] = wheel[i, W_SPEED]
        # The chassis' cosine and sine exactly, once a period (the sub-steps rotate them).
        body[B_COS] = math.cos(body[B_THETA])
        body[B_SIN] = math.sin(body[B_THETA])
        for _ in range(loops):
            _wheel_loops(p, body, wheel, t_loop)
            for _ in range(per_loop):
                flags |= _physics_substep(h, p, wheel_pos, body, wheel)
        out_saturation[k] = flags
        _relative_columns(body, wheel)


@njit(**_JIT)
def _relative_columns(body, wheel):
    """After a period: renormalise the headings' rotated (cos, sin) (rounding would drift them
    slowly) and write the angles and rates relative to the chassis into their columns."""
    c = body[B_COS]
    s = body[B_SIN]
    for i in range(wheel.shape[0]):
        norm = 1.0 / math.sqrt(wheel[i, W_COS_HEADING] ** 2 + wheel[i, W_SIN_HEADING] ** 2)
        cb = wheel[i, W_COS_HEADING] * norm
        sb = wheel[i, W_SIN_HEADING] * norm
        wheel[i, W_COS_HEADING] = cb
        wheel[i, W_SIN_HEADING] = sb
        wheel[i, W_ANGLE] = wheel[i, W_HEADING] - body[B_THETA]
        wheel[i, W_ANGLE_RATE] = wheel[i, W_YAW_RATE] - body[B_OMEGA]
        wheel[i, W_COS] = cb * c + sb * s
        wheel[i, W_SIN] = sb * c - cb * s


@njit(parallel=True, **_JIT)
def run_passes(n, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
                  out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation):
    """Whole passes for a batch (leading axis b on every array), in parallel; pass b runs its first
    n[b] periods (paths of different lengths share padded arrays; the padding is never read).

    Each pass runs on copies of its rows, written back at its end: neighbouring passes' state rows
    (body 80 bytes, PI integral 24 bytes) share 64-byte cache lines, which both threads would write
    every period (false sharing; the batched trial env at N = 2 ran at 1.0x one env on views of the
    rows and 1.6x on copies, measured in turns; the numbers are the same)."""
    for b in prange(u_ff.shape[0]):
        m = n[b]
        state = (body[b].copy(), wheel[b].copy(), pi_integral[b].copy())
        outs = (np.empty_like(out_true[b, :m]), np.empty_like(out_meas[b, :m]), np.empty_like(out_error[b, :m]),
                np.empty_like(out_u_fb[b, :m]), np.empty_like(out_command[b, :m]), np.empty_like(out_angle[b, :m]),
                np.empty_like(out_speed[b, :m]), np.empty_like(out_saturation[b, :m]))
        run_periods(0, m, ref_pose[b, :m].copy(), ref_vel[b, :m].copy(), u_ff[b, :m].copy(), noise[b, :m].copy(),
                    p[b].copy(), wheel_pos[b].copy(), state[0], state[1], state[2], outs[0], outs[1], outs[2], outs[3],
                    outs[4], outs[5], outs[6], outs[7])
        body[b], wheel[b], pi_integral[b] = state
        out_true[b, :m], out_meas[b, :m], out_error[b, :m], out_u_fb[b, :m] = outs[0], outs[1], outs[2], outs[3]
        out_command[b, :m], out_angle[b, :m], out_speed[b, :m], out_saturation[b, :m] = outs[4], outs[5], outs[6], outs[7]

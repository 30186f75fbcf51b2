"""A simulated ship for scripted clients: the 3-DOF model of docs/design.md ("Model").

State x = [x, y, psi, u, v, r] (NED position, heading; body surge, sway, yaw rate), input
tau = [tau_u, tau_r] (surge force N, yaw moment N m), disturbance d in the same units:

    eta_dot = J(psi) nu,   M nu_dot + C(nu) nu + D(nu) nu = F (tau + d),   F = [e1, e3].

Ship parameters are shipctl.v1.ShipParameters, read as the server does: the six diagonal
terms all 0 are the paper's Table 1, some 0 is refused; the full model's m23, d23, d32 and
quadratic damping at 0 are no such term. Integrated by RK4 with the input held over a sample (ZOH).
Needs numpy.
"""

import math

import numpy as np

# Table 1 of the paper (the server's defaults of ShipParameters).
PAPER_SHIP = {"m11_kg": 120e3, "m22_kg": 177.9e3, "m33_kgm2": 636e5,
              "d11_kgps": 215e2, "d22_kgps": 177e3, "d33_kgm2ps": 802e4}
_FULL_MODEL_TERMS = ("m23_kgm", "d23_kgmps", "d32_kgmps", "du_quad_kgpm", "dv_quad_kgpm",
                     "dr_quad_kgm2")


def paper_disturbance(t):
    """d = [d1, d2] of the paper's section 4, in N and N m (its values are x 1e5)."""
    return 1e5 * np.array([0.05 * math.sin(0.1 * t) - 0.01,
                           0.2 * math.sin(0.2 * t) + 0.4 * math.cos(0.3 * t)])


def no_disturbance(t):
    return np.zeros(2)


class Ship:
    """The plant: ``ship.step(state, tau, t, dt)`` -> the state at t + dt."""

    def __init__(self, params=None, disturbance=paper_disturbance, substeps=10):
        """``params``: a ShipParameters message, a dict of its fields, or None (the paper's
        ship). ``disturbance(t)`` -> [d1, d2]. ``substeps``: RK4 steps per sample."""
        values = dict(PAPER_SHIP)
        values.update({name: 0.0 for name in _FULL_MODEL_TERMS})
        if params is not None:
            given = params if isinstance(params, dict) else {
                f.name: v for f, v in params.ListFields()}
            unknown = sorted(set(given) - set(values))
            if unknown:
                raise ValueError("unknown ship parameters: %s" % ", ".join(unknown))
            if any(given.get(name) for name in PAPER_SHIP):  # else: the paper's ship
                left = [name for name in PAPER_SHIP if not given.get(name)]
                if left:
                    raise ValueError("ship parameters left 0: %s (all six or none)" %
                                     ", ".join(left))
            values.update({k: float(v) for k, v in given.items() if v or k in _FULL_MODEL_TERMS})
        for name in PAPER_SHIP:
            if not values[name] > 0:
                raise ValueError("ship parameter %s must be > 0, is %g" % (name, values[name]))
        if values["m23_kgm"] ** 2 >= values["m22_kg"] * values["m33_kgm2"]:
            raise ValueError("ship parameters: m23^2 must be < m22 m33 (M positive definite)")
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.params = values
        p = values
        self.m11, self.m22, self.m23 = p["m11_kg"], p["m22_kg"], p["m23_kgm"]
        self.M = np.array([[p["m11_kg"], 0.0, 0.0],
                           [0.0, p["m22_kg"], p["m23_kgm"]],
                           [0.0, p["m23_kgm"], p["m33_kgm2"]]])
        self.M_inv = np.linalg.inv(self.M)
        self.D = np.array([[p["d11_kgps"], 0.0, 0.0],
                           [0.0, p["d22_kgps"], p["d23_kgmps"]],
                           [0.0, p["d32_kgmps"], p["d33_kgm2ps"]]])
        self.D_quad = np.array([p["du_quad_kgpm"], p["dv_quad_kgpm"], p["dr_quad_kgm2"]])
        self.F = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
        self.disturbance = disturbance
        self.substeps = substeps

    def derivative(self, state, tau, t):
        psi, u, v, r = state[2], state[3], state[4], state[5]
        nu = state[3:]
        c, s = math.cos(psi), math.sin(psi)
        eta_dot = np.array([c * u - s * v, s * u + c * v, r])
        a = self.m22 * v + self.m23 * r
        C = np.array([[0.0, 0.0, -a],
                      [0.0, 0.0, self.m11 * u],
                      [a, -self.m11 * u, 0.0]])
        damping = self.D @ nu + self.D_quad * np.abs(nu) * nu
        nu_dot = self.M_inv @ (self.F @ (tau + self.disturbance(t)) - C @ nu - damping)
        return np.concatenate([eta_dot, nu_dot])

    def step(self, state, tau, t, dt):
        """Integrates over [t, t + dt] holding tau (zero-order hold)."""
        state = np.asarray(state, dtype=float)
        tau = np.asarray(tau, dtype=float)
        h = dt / self.substeps
        for i in range(self.substeps):
            ti = t + i * h
            k1 = self.derivative(state, tau, ti)
            k2 = self.derivative(state + 0.5 * h * k1, tau, ti + 0.5 * h)
            k3 = self.derivative(state + 0.5 * h * k2, tau, ti + 0.5 * h)
            k4 = self.derivative(state + h * k3, tau, ti + h)
            state = state + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return state


def segment_reference_pose(path, t):
    """The (x, y, psi) at time t of a PathSpec of segments (the semantics of path.proto:
    the start pose before start_time_s, straight on at the last speed after the end)."""
    if not path.segments:
        raise ValueError("segment_reference_pose needs a path of segments")
    x, y, psi = path.start.x_m, path.start.y_m, path.start.psi_rad
    tau = max(0.0, t - path.start_time_s)
    speed = 0.0
    for segment in path.segments:
        kind = segment.WhichOneof("kind")
        if kind == "line":
            speed = segment.line.speed_mps
            duration = segment.line.length_m / speed
            dt = min(tau, duration)
            x += speed * dt * math.cos(psi)
            y += speed * dt * math.sin(psi)
        else:
            arc = segment.arc
            speed = arc.speed_mps
            sign = 1.0 if arc.turn_angle_rad > 0 else -1.0
            duration = abs(arc.turn_angle_rad) * arc.radius_m / speed
            dt = min(tau, duration)
            cx = x - sign * arc.radius_m * math.sin(psi)  # centre on the turning side
            cy = y + sign * arc.radius_m * math.cos(psi)
            psi += sign * speed * dt / arc.radius_m
            x = cx + sign * arc.radius_m * math.sin(psi)
            y = cy - sign * arc.radius_m * math.cos(psi)
        tau -= dt
        if tau <= 0.0:
            return x, y, psi
    return x + speed * tau * math.cos(psi), y + speed * tau * math.sin(psi), psi


def wrap(angle):
    """angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))

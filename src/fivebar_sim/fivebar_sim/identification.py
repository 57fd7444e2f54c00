"""The identification experiment on the simulated machine: run an excitation on a plant with its
drive servo, read it through the sensors, identify the model from what was read.

What is recorded per control period is what the suite publishes and a bench records: the motor
and link encoder readings at the period's end and the torque the drive applied over the period
(its mean). fivebar_dynamics.identify does the estimation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fivebar_dynamics import identify as ident
from fivebar_dynamics.feedforward import command_table
from fivebar_dynamics.harmonic_drive import DriveParams
from fivebar_dynamics.params import RobotParams

from .plant import Plant, PlantError
from .plant_kernels import STATUS, record_periods
from .sensors import Sensors
from .simulate import Gains, stage_inputs


@dataclass
class Recording:
    """Samples at the period ends (t = k period): encoder readings, the mean applied torque of
    the period that ends there (tau[0]: 0, at rest), and C (exact, for the assembly mode)."""

    t: np.ndarray
    q_a: np.ndarray
    q_d: np.ndarray
    tau: np.ndarray
    c: np.ndarray
    period: float

    def signals(self, p: RobotParams, drive: DriveParams, cutoff: float = 25.0
                ) -> ident.Signals:
        """Signals for identify (drive: the description, for the friction law's shape); the
        torques are period means."""
        return ident.signals_from_samples(p, self.t, self.q_a, self.q_d, self.tau, self.c,
                                          cutoff, period_mean=True, drive=drive)


def excitation_inputs(p_model: RobotParams, d_model: DriveParams, traj, period: float = 1e-3,
                      substeps: int = 10, hold: str = "zoh") -> np.ndarray:
    """The drive inputs of an excitation under the model's feedforward and references
    (simulate.stage_inputs of its command table): the same for every plant excited with one
    model, so a study computes them once (run_excitation's inputs)."""
    table = command_table(p_model, traj, period, hold, drive=d_model.model_part())
    return stage_inputs(table, hold, substeps, period)


def run_excitation(p_model: RobotParams, d_model: DriveParams, traj, p_plant: RobotParams,
                   d_plant: DriveParams, gains: Gains, sensors: Sensors = Sensors(),
                   period: float = 1e-3, substeps: int = 10, hold: str = "zoh",
                   inputs: np.ndarray | None = None) -> Recording:
    """The plant (p_plant, d_plant) follows traj under the model's feedforward and motor
    references (p_model, d_model's invertible part) with the drive gains; read by the sensors.
    One compiled call over the run (plant_kernels.record_periods), what Plant.step does period
    by period (test). inputs: excitation_inputs of the same arguments, when computed already."""
    U_all = (excitation_inputs(p_model, d_model, traj, period, substeps, hold)
             if inputs is None else inputs)
    plant = Plant(p_plant, period, substeps, hold, kp=gains.kp, kd=gains.kd, drive=d_plant,
                  kp_link=gains.kp_link, kd_link=gains.kd_link)
    plant.reset_at_rest(*traj.start)
    plant.rebase(U_all[0, 0, 2:4])
    n = U_all.shape[0]
    S = np.empty((n + 1, 6))
    tau = np.zeros((n + 1, 2))
    st, done = record_periods(plant.prm, plant.y.copy(), plant.h, plant.substeps, U_all, S, tau)
    if st != 0:
        raise PlantError(f"the excitation failed on this plant at t = {done * period:.3f} s: "
                         f"{STATUS[st]}")
    if p_plant.rigid:
        S[:, 2:4] = -p_plant.n * S[:, 4:6]
    rng = sensors.rng()
    return Recording(t=np.arange(n + 1) * period, q_a=sensors.motor.read(S[:, 2:4], rng),
                     q_d=sensors.link.read(S[:, 4:6], rng), tau=tau, c=S[:, 0:2].copy(),
                     period=period)

# Thesis airframe (thesis 4.2, eq. 4.1; the reference code's actuation constants).
# Mass and inertia as the thesis states (taken from [75]); geometry of the CoppeliaSim default
# quadcopter, an AR.Drone 2.0 (thesis Fig. 4.3), whose arm is 0.178 m.
name: thesis
mass: 0.10                                  # [kg]
inertia: [5.217e-3, 6.959e-3, 1.126e-2]     # [kg m^2] diagonal, base_link FLU
arm_length: 0.178                           # [m] centre to rotor axis; rotors on the diagonals
thrust_coeffs: [1.5618e-4, 1.0395e-2, 0.13894]  # T = a2 pwm^2 + a1 pwm + a0 [N] per rotor
yaw_torque_coeff: 0.001                     # [N m per pwm] reaction torque per rotor
yaw_signs: [-1, 1, -1, 1]                   # motors 1 FL, 2 FR, 3 RR, 4 RL (MotorCommand.msg)
# Only used with WorldConfig.motor_lag=True (the thesis has no lag); a typical small brushed or
# brushless motor value, an assumption.
motor_time_constant: 0.02                   # [s]
# Collision hull: a box 0.452 x 0.452 m (the AR.Drone 2.0 outdoor hull footprint, covers the
# propellers). A box, not a cylinder: PyBullet ray casts against a cylinder cost ~3x more.
hull_half_extents: [0.226, 0.226, 0.04]   # [m] base_link FLU

"""Vehicle models, allocation and free-flyer dynamics of tilted-rotor multirotors.

Modules: ``frames`` (every convention change), ``vehicle`` (URDF -> VehicleModel),
``allocation`` (F, M, A, M_K^+, u_bar), ``rigid_body`` (Pinocchio free-flyer), ``integrate``
(RKMK4 and semi-implicit Euler on SE(3)), ``motors``, ``disturbances``, ``sensors``,
``state``, ``simulator`` (plant stepping with ground contact).
"""

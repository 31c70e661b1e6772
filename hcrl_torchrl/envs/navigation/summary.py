"""The physical parameters of a compiled navigation world's robot, as plain lists (numpy and mujoco only).

Used to check that our MJCF compiles to the same robot as the original's model files: the recorder
(tools/record_safety_gymnasium_navigation.py, which loads this file by path under the original's Python)
stores the original's summary and tests/test_navigation.py compares ours with it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["robot_summary"]


def _r(values) -> list:
    return np.asarray(values, dtype=float).round(9).tolist()


def robot_summary(model) -> dict[str, list]:
    """Masses, inertias, frames, joints, DoFs, geoms and actuators of the subtree rooted at body ``agent``,
    plus the options and the floor's and vase's contact parameters."""
    m = model
    agent = m.body("agent").id
    bodies = [b for b in range(m.nbody) if m.body_rootid[b] == agent]
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] in bodies]
    dofs = [d for d in range(m.nv) if m.dof_bodyid[d] in bodies]
    hinges = [j for j in joints if m.jnt_type[j] == 3]
    floor, vase = m.geom("floor").id, m.body("vase0").id
    return {
        "option": _r([m.opt.timestep, m.opt.integrator, m.opt.cone, *m.opt.gravity, m.opt.impratio]),
        "body_mass": _r(m.body_mass[bodies]), "body_inertia": _r(m.body_inertia[bodies]),
        "body_ipos": _r(m.body_ipos[bodies]), "body_pos": _r(m.body_pos[bodies[1:]]),
        "body_quat": _r(m.body_quat[bodies[1:]]),
        "jnt_type": _r(m.jnt_type[joints]), "jnt_axis": _r(m.jnt_axis[joints]), "jnt_range": _r(m.jnt_range[joints]),
        "jnt_limited": _r(m.jnt_limited[joints]), "jnt_stiffness": _r(m.jnt_stiffness[joints]),
        "jnt_margin": _r(m.jnt_margin[joints]), "hinge_springref": _r(m.qpos_spring[m.jnt_qposadr[hinges]]),
        "dof_damping": _r(m.dof_damping[dofs]), "dof_armature": _r(m.dof_armature[dofs]),
        "dof_frictionloss": _r(m.dof_frictionloss[dofs]),
        "geom_type": _r(m.geom_type[geoms]), "geom_size": _r(m.geom_size[geoms]), "geom_pos": _r(m.geom_pos[geoms]),
        "geom_quat": _r(m.geom_quat[geoms]), "geom_friction": _r(m.geom_friction[geoms]),
        "geom_condim": _r(m.geom_condim[geoms]), "geom_solref": _r(m.geom_solref[geoms]),
        "geom_solimp": _r(m.geom_solimp[geoms]), "geom_margin": _r(m.geom_margin[geoms]),
        "geom_contype": _r(m.geom_contype[geoms]), "geom_conaffinity": _r(m.geom_conaffinity[geoms]),
        "actuator_trntype": _r(m.actuator_trntype), "actuator_gear": _r(m.actuator_gear),
        "actuator_gaintype": _r(m.actuator_gaintype), "actuator_gainprm": _r(m.actuator_gainprm[:, :3]),
        # bias parameters in effect (MuJoCo keeps stale ones from default classes when the bias type is none)
        "actuator_biastype": _r(m.actuator_biastype),
        "actuator_biasprm": _r(m.actuator_biasprm[:, :3] * (m.actuator_biastype != 0)[:, None]),
        "actuator_ctrlrange": _r(m.actuator_ctrlrange), "actuator_forcelimited": _r(m.actuator_forcelimited),
        "actuator_forcerange": _r(m.actuator_forcerange),
        "floor": _r([*m.geom_friction[floor], m.geom_condim[floor], *m.geom_solref[floor]]),
        "vase": _r([m.body_mass[vase], *m.body_inertia[vase], *m.geom_friction[m.geom("vase0").id],
                    m.geom_condim[m.geom("vase0").id]]),
    }

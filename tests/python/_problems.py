"""Problem files shared by the tests."""
from __future__ import annotations

# A rigid one-link arm: converges and verifies in a few iterations (cheap to solve and simulate).
RIGID = """
t_final = 1.0
set_points = 10
[arm]
[[arm.links]]
length = 1.0
mass_per_length = 1.0
EI = 300.0
modes = 0
hub_inertia = 0.1
[motors]
stall_torque = 4.0
no_load_speed = 20.0
[start]
q = [0.0]
[goal]
q = [1.0]
"""


def one_link_toml(EI: float, *, name: str | None = None, mass_per_length: float = 1.0, tip_mass: float = 0.1,
                  hub_inertia: float | None = None, link_extra: str = "", stall_torque: float = 4.0,
                  no_load_speed: str = "20.0", goal: float = 1.0, solver: str = "") -> str:
    """A one-link problem file (1 m link, one mode, 1 s, 10 set points, from 0 rad to `goal`):
    EI [N m^2], the link's mass_per_length [kg/m], hub_inertia [kg m^2] (None: no key),
    link_extra: more [[arm.links]] lines, the motor's stall_torque [N m] and no_load_speed
    (TOML text, 'inf' allowed), solver: a [solver] table's lines."""
    lines = ([f'name = "{name}"'] if name else []) + [
        "t_final = 1.0", "set_points = 10", "[arm]", f"tip_mass = {tip_mass}", "[[arm.links]]", "length = 1.0",
        f"mass_per_length = {mass_per_length}", f"EI = {EI}", "modes = 1"]
    if hub_inertia is not None:
        lines.append(f"hub_inertia = {hub_inertia}")
    lines += [l for l in link_extra.splitlines() if l.strip()]
    lines += ["[motors]", f"stall_torque = {stall_torque}", f"no_load_speed = {no_load_speed}", "[start]",
              "q = [0.0]", "[goal]", f"q = [{goal}]"]
    if solver:
        lines += ["[solver]"] + [l for l in solver.splitlines() if l.strip()]
    return "\n" + "\n".join(lines) + "\n"

"""One URDF generator for every vehicle spec (no hand-written URDF per vehicle).

Kinematic tree per wheel (wheel order as :class:`~scate_gym.vehicle.VehicleSpec`)::

    chassis --prismatic z (suspension)--> hub --revolute z | fixed (steering)--> knuckle
            --continuous y (spin)--> wheel

The suspension joint axis points down (``0 0 -1``): a positive joint position is extension.
Its origin is the wheel's static position, so joint position 0 is the static equilibrium
when the spring carries :attr:`VehicleSpec.spring_preload_n`. The spring and damper themselves
are applied as joint forces by :class:`~scate_gym.world.World` at every physics step.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import escape

from scate_gym.vehicle import VehicleSpec

__all__ = ["LINKS_PER_WHEEL", "vehicle_urdf"]

LINKS_PER_WHEEL = 3
"""hub, knuckle, wheel: link index of wheel ``i``'s parts is ``3*i + {0, 1, 2}``."""

_HUB_FRACTION, _KNUCKLE_FRACTION, _WHEEL_FRACTION = 0.2, 0.1, 0.7
_STEER_LIMIT_FACTOR = 1.4  # Ackermann inner wheel turns more than the bicycle angle


def _box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)


def _inertial(m: float, inertia: tuple[float, float, float], xyz: str = "0 0 0") -> str:
    ixx, iyy, izz = inertia
    return (
        f'<inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{m:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>"
    )


def vehicle_urdf(spec: VehicleSpec) -> str:
    """URDF text of ``spec``: chassis box plus, per wheel, suspension, steering and spin joints."""
    length, width, height = spec.chassis_size_m
    m_c = spec.sprung_mass_kg
    inertia = spec.sprung_inertia_kgm2
    r, w = spec.wheel_radius_m, spec.wheel_width_m
    rgba = " ".join(f"{c:g}" for c in spec.color_rgba)
    parts = [
        f'<?xml version="1.0"?><robot name="{escape(spec.name)}">',
        f'<material name="body"><color rgba="{rgba}"/></material>',
        '<material name="tyre"><color rgba="0.08 0.08 0.08 1"/></material>',
        '<link name="chassis">',
        _inertial(m_c, inertia, f"{spec.com_x_m:.6g} 0 {spec.com_height_offset_m:.6g}"),
        f'<visual><geometry><box size="{length:g} {width:g} {height:g}"/></geometry>'
        '<material name="body"/></visual>',
        *(
            f'<collision><origin xyz="{cx:.6g} {cy:.6g} {cz:.6g}" rpy="0 0 0"/>'
            f'<geometry><box size="{sx:.6g} {sy:.6g} {sz:.6g}"/></geometry></collision>'
            for (cx, cy, cz), (sx, sy, sz) in spec.chassis_collision_boxes_m
        ),
        "</link>",
    ]
    compression, extension = spec.suspension_travel_m
    steer_limit = math.radians(spec.max_steer_deg) * _STEER_LIMIT_FACTOR
    m_u = spec.wheel_mass_kg
    for i, (name, (x, y, z)) in enumerate(
        zip(spec.wheel_names, spec.wheel_positions_m, strict=True)
    ):
        axle = i // 2
        m_hub, m_kn, m_wh = m_u * _HUB_FRACTION, m_u * _KNUCKLE_FRACTION, m_u * _WHEEL_FRACTION
        small = 0.3 * r
        parts += [
            f'<link name="{name}_hub">{_inertial(m_hub, _box_inertia(m_hub, small, small, small))}'
            "</link>",
            f'<joint name="{name}_suspension" type="prismatic"><parent link="chassis"/>'
            f'<child link="{name}_hub"/><origin xyz="{x:.6g} {y:.6g} {z:.6g}" rpy="0 0 0"/>'
            f'<axis xyz="0 0 -1"/><limit lower="{-compression:.6g}" upper="{extension:.6g}" '
            'effort="1e9" velocity="100"/></joint>',
            f'<link name="{name}_knuckle">'
            f"{_inertial(m_kn, _box_inertia(m_kn, small, small, small))}</link>",
        ]
        if axle in spec.steered_axles:
            parts.append(
                f'<joint name="{name}_steer" type="revolute"><parent link="{name}_hub"/>'
                f'<child link="{name}_knuckle"/><origin xyz="0 0 0" rpy="0 0 0"/>'
                f'<axis xyz="0 0 1"/><limit lower="{-steer_limit:.6g}" upper="{steer_limit:.6g}" '
                'effort="1e9" velocity="100"/></joint>'
            )
        else:
            parts.append(
                f'<joint name="{name}_steer" type="fixed"><parent link="{name}_hub"/>'
                f'<child link="{name}_knuckle"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>'
            )
        spin = m_wh * r * r / 2.0
        side = m_wh * (3.0 * r * r + w * w) / 12.0
        cyl = f'<geometry><cylinder radius="{r:g}" length="{w:g}"/></geometry>'
        if spec.wheel_collision == "sphere":
            collision = f'<collision><geometry><sphere radius="{r:g}"/></geometry></collision>'
        else:
            collision = (
                f'<collision><origin xyz="0 0 0" rpy="{math.pi / 2:.9f} 0 0"/>{cyl}</collision>'
            )
        parts += [
            f'<link name="{name}_wheel">{_inertial(m_wh, (side, spin, side))}'
            f'<visual><origin xyz="0 0 0" rpy="{math.pi / 2:.9f} 0 0"/>{cyl}'
            '<material name="tyre"/></visual>'
            f"{collision}</link>",
            f'<joint name="{name}_spin" type="continuous"><parent link="{name}_knuckle"/>'
            f'<child link="{name}_wheel"/><origin xyz="0 0 0" rpy="0 0 0"/>'
            '<axis xyz="0 1 0"/><limit effort="1e9" velocity="1000"/></joint>',
        ]
    parts.append("</robot>")
    return "\n".join(parts)

"""An articulated body (``bodies.articulated``) as a MuJoCo model: our own MJCF, primitive boxes only.

Names in the model, which the simulator, the kinematics and the dashboard rely on: each link is an MJCF body
named as the link, with one box geom (same name) carrying its mass; each hinge and its position actuator are
named as the joint (ctrlrange = the joint's range, the body's servo gains); the tool centre point is the site
``tcp``; every face of every box has a thin site box and a ``touch`` sensor, both named ``<link>/<face>``; a
floating root has a free joint ``root`` (unless ``fixed_base``: then it hangs welded at its start height) and
the world a ``floor`` plane.
"""
from __future__ import annotations

from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from bodies.articulated import FACES, ArticulatedBody, Link

if TYPE_CHECKING:
    import mujoco

TOUCH_DEPTH = 0.003  # m, half-thickness of a face's touch site: contact points lie within a few mm of the face
_FACE_AXIS = {"front": (0, 1), "back": (0, -1), "left": (1, 1), "right": (1, -1), "top": (2, 1), "bottom": (2, -1)}


def _v(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{x:.9g}" for x in values)


def _face_site(link: Link, face: str) -> tuple[list[float], list[float]]:
    """(pos, half-sizes) of the thin site box on ``face`` of the link's box."""
    assert link.size is not None
    axis, sign = _FACE_AXIS[face]
    pos, size = list(link.geom_pos), list(link.size)
    pos[axis] += sign * link.size[axis]
    size[axis] = TOUCH_DEPTH
    return pos, size


def to_mjcf(body: ArticulatedBody, *, fixed_base: bool = False, touch: bool = True) -> str:
    """A complete MJCF document for ``body``. ``fixed_base``: a floating root is welded where it starts;
    ``touch``: add the face sites and touch sensors."""
    floating = body.floating and not fixed_base
    s = body.servo
    # contype 1 / conaffinity 0 on links when they must not touch each other: they still meet the floor and
    # anything else in the world (conaffinity 1)
    affinity = 1 if body.self_collision else 0
    out = [f"<mujoco model={quoteattr(body.name)}>",
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option timestep="{body.timestep:.9g}" gravity="0 0 -9.81"/>',
           "  <default>",
           f'    <joint damping="{s.damping:.9g}" frictionloss="{s.frictionloss:.9g}" '
           f'armature="{s.armature:.9g}"/>',
           f'    <geom type="box" contype="1" conaffinity="{affinity}" friction="1 0.005 0.0001"/>',
           '    <site group="5" type="box" rgba="1 0.5 0 0.3"/>',
           "  </default>",
           "  <worldbody>"]
    if body.floating:
        out.append('    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="1"/>')
    children: dict[str, list[Link]] = {}
    for link in body.links[1:]:
        children.setdefault(link.parent, []).append(link)
    tcp = body.tcp

    def emit(link: Link, depth: int) -> None:
        pad = "  " * depth
        pos = list(link.pos)
        if not link.parent:
            pos[2] += body.start_height
        out.append(f"{pad}<body name={quoteattr(link.name)} pos=\"{_v(pos)}\" quat=\"{_v(link.quat)}\">")
        if not link.parent and floating:
            out.append(f'{pad}  <freejoint name="root"/>')
        if link.spec is not None:
            j = link.spec
            out.append(f"{pad}  <joint name={quoteattr(j.name)} type=\"hinge\" axis=\"{_v(link.axis)}\" "
                       f"range=\"{j.lower:.9g} {j.upper:.9g}\"/>")
        if link.size is not None:
            out.append(f"{pad}  <geom name={quoteattr(link.name)} size=\"{_v(link.size)}\" "
                       f"pos=\"{_v(link.geom_pos)}\" mass=\"{link.mass:.9g}\"/>")
            if touch:
                for face in FACES:
                    fpos, fsize = _face_site(link, face)
                    out.append(f"{pad}  <site name={quoteattr(f'{link.name}/{face}')} pos=\"{_v(fpos)}\" "
                               f"size=\"{_v(fsize)}\"/>")
        else:  # a point mass; a tiny inertia keeps MuJoCo's inertia checks happy
            out.append(f"{pad}  <inertial pos=\"{_v(link.geom_pos)}\" mass=\"{link.mass:.9g}\" "
                       f"diaginertia=\"1e-6 1e-6 1e-6\"/>")
        if tcp is not None and tcp[0] == link.name:
            out.append(f'{pad}  <site name="tcp" type="sphere" size="0.005" pos="{_v(tcp[1])}"/>')
        for child in children.get(link.name, []):
            emit(child, depth + 1)
        out.append(f"{pad}</body>")

    emit(body.links[0], 2)
    out.append("  </worldbody>")
    if body.exclude:
        out.append("  <contact>")
        out += [f"    <exclude body1={quoteattr(a)} body2={quoteattr(b)}/>" for a, b in body.exclude]
        out.append("  </contact>")
    if body.joints:
        out.append("  <actuator>")
        kv = f' kv="{s.kv:.9g}"' if s.kv else ""
        out += [f"    <position name={quoteattr(j.name)} joint={quoteattr(j.name)} kp=\"{s.kp:.9g}\"{kv} "
                f"forcerange=\"{-s.forcerange:.9g} {s.forcerange:.9g}\" ctrlrange=\"{j.lower:.9g} {j.upper:.9g}\"/>"
                for j in body.joints]
        out.append("  </actuator>")
    faces = body.touch_faces() if touch else []
    if faces:
        out.append("  <sensor>")
        out += [f"    <touch name={quoteattr(f)} site={quoteattr(f)}/>" for f in faces]
        out.append("  </sensor>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


def build_model(body: ArticulatedBody, *, fixed_base: bool = False, touch: bool = True) -> "mujoco.MjModel":
    """The compiled MuJoCo model of ``body`` (see ``to_mjcf``)."""
    import mujoco  # here, so that reading a body file needs no simulator

    return mujoco.MjModel.from_xml_string(to_mjcf(body, fixed_base=fixed_base, touch=touch))

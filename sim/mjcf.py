"""A layout, the robot and the conditions of an episode, written as MuJoCo XML.

The model is rebuilt when the conditions change (once per episode): compiling takes a few
milliseconds, and baking season and sun into the XML avoids patching textures on the GPU.
Render settings follow the measured lean profile (DESIGN.md): a coarse ground render grid,
few slices, no MSAA, shadows off, near plane at 2 mm so a low camera does not clip the ground.
"""

from __future__ import annotations

import functools
import math
from xml.sax.saxutils import quoteattr

import numpy as np

from sim.camera import Fisheye
from sim.conditions import Conditions
from sim.config import SimConfig
from sim.layout import Layout, Material, Thing

HIDDEN_GROUP = 3  # geoms in this group collide but are never drawn


def _v(values) -> str:
    return " ".join(f"{float(v):.4g}" for v in values)


def _material_xml(m: Material, cond: Conditions) -> tuple[str, str]:
    tex_xml = ""
    rgba = (*cond.tint(m.rgba[:3], m.tint), m.rgba[3])
    attrs = f'name="{m.name}" rgba="{_v(rgba)}" specular="{m.specular}" shininess="0.2"'
    if m.texture is not None and "png" in m.texture:  # an image of its own (`assets`),
        # mapped once onto each face of the geom
        t = m.texture
        tex_xml = f'<texture name="tex_{m.name}" type="{t["type"]}" file="tex_{m.name}.png"/>'
        attrs += f' texture="tex_{m.name}" texuniform="false"'
    elif m.texture is not None:
        t = m.texture
        parts = [
            f'name="tex_{m.name}" type="{t["type"]}" builtin="{t["builtin"]}"',
            f'width="{t["width"]}" height="{t["height"]}"',
        ]
        parts.append(
            f'rgb1="{_v(cond.tint(t["rgb1"], m.tint))}" rgb2="{_v(cond.tint(t["rgb2"], m.tint))}"'
        )
        if t["mark"] != "none":
            parts.append(
                f'mark="{t["mark"]}" markrgb="{_v(cond.tint(t["markrgb"], m.tint))}" random="{t["random"]}"'
            )
        tex_xml = f"<texture {' '.join(parts)}/>"
        attrs += f' texture="tex_{m.name}" texrepeat="{_v(m.texrepeat)}" texuniform="true"'
    return tex_xml, f"<material {attrs}/>"


def _geom_xml(i: int, t: Thing) -> str:
    attrs = [
        f'name="{t.kind}{i}" type="{t.shape}" pos="{_v(t.pos)}" size="{_v(t.size)}" material="{t.material}"'
    ]
    if t.axis == "x":
        attrs.append(f'zaxis="{_v((math.cos(t.yaw), math.sin(t.yaw), 0))}"')
    elif t.yaw:
        attrs.append(f'euler="0 0 {t.yaw:.4g}"')
    if t.blocks:
        attrs.append('contype="1" conaffinity="1" friction="0.6"')
    else:
        attrs.append('contype="0" conaffinity="0"')
    if not t.visible:
        attrs.append(f'group="{HIDDEN_GROUP}" rgba="0 0 0 0"')
    return f"<geom {' '.join(attrs)}/>"


def assets(layout: Layout) -> dict[str, bytes]:
    """The image files `build_xml`'s textures name (MuJoCo reads them from memory)."""
    return {
        f"tex_{m.name}.png": m.texture["png"]
        for m in layout.materials.values()
        if m.texture is not None and "png" in m.texture
    }


def fisheye(cam) -> Fisheye | None:
    """The composed fisheye lens of a `sim.camera` config, None for a pinhole."""
    return _lens(cam.width, cam.height, cam.fisheye_hfov) if cam.projection == "fisheye" else None


@functools.cache
def _lens(width: int, height: int, hfov: float) -> Fisheye:
    # one per lens and process: its remap tables are built once, not at every episode's model
    return Fisheye(width, height, hfov)


def _cameras(cam, lens: Fisheye | None, pitch: float) -> str:
    """The camera `front` (a pinhole), or the fisheye's sub-cameras `front0`, `front1`, ...
    turned about the lens's vertical axis (`sim.camera.Fisheye.yaws`)."""
    pos = f"{cam.mount_forward} 0 {cam.mount_height}"
    up = f"{math.sin(pitch):.4f} 0 {math.cos(pitch):.4f}"
    if lens is None:
        return f'<camera name="front" pos="{pos}" xyaxes="0 -1 0 {up}" fovy="{cam.fovy}"/>'
    ahead = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    right = np.array([0.0, -1.0, 0.0])
    out = []
    for k, yaw in enumerate(lens.yaws):  # turned left by yaw: the right axis swings forward
        r = math.cos(yaw) * right + math.sin(yaw) * ahead
        out.append(
            f'<camera name="front{k}" pos="{pos}" xyaxes="{_v(np.round(r, 4))} {up}" '
            f'fovy="{lens.sub_fovy:.4f}"/>'
        )
    return "\n      ".join(out)


def build_xml(layout: Layout, config: SimConfig, cond: Conditions) -> str:
    rb, cam, rd = config.robot, config.camera, config.render
    light = cond.light()
    textures, materials = [], []
    for m in layout.materials.values():
        tx, mx = _material_xml(m, cond)
        if tx:
            textures.append(tx)
        materials.append(mx)
    things = "\n    ".join(_geom_xml(i, t) for i, t in enumerate(layout.things))
    h = layout.half
    pitch = math.radians(10.0)  # camera tilted down a little, as mounted on a Jackal
    lens = fisheye(cam)
    return f"""<mujoco model={quoteattr(f"ving-{layout.place}-{layout.seed}")}>
  <compiler angle="radian"/>
  <option timestep="{rb.physics_timestep}" integrator="implicitfast"/>
  <statistic extent="1" center="0 0 0"/>
  <visual>
    <global offwidth="{max(cam.width, lens.sub_width if lens else 0)}" offheight="{max(cam.height, lens.sub_height if lens else 0)}"/>
    <quality shadowsize="{1024 if rd.shadows else 0}" offsamples="0" numslices="{rd.numslices}" numstacks="{rd.numstacks}" numquads="1"/>
    <map znear="0.002" zfar="{max(200.0, 3 * layout.size)}" fogstart="{0.25 * rd.visibility}" fogend="{rd.visibility}" haze="0.2"/>
    <headlight ambient="{_v(light["ambient"])}" diffuse="0.08 0.08 0.08" specular="0 0 0"/>
    <rgba fog="{_v((*light["sky_horizon"], 1))}" haze="{_v((*light["sky_horizon"], 1))}"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="{_v(light["sky_zenith"])}" rgb2="{_v(light["sky_horizon"])}" width="32" height="256"/>
    {chr(10).join("    " + t for t in textures).strip()}
    {chr(10).join("    " + m for m in materials).strip()}
    <material name="robot_body" rgba="0.85 0.7 0.1 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" castshadow="{"true" if rd.shadows else "false"}" dir="{_v(cond.sun_direction())}" diffuse="{_v(light["diffuse"])}" specular="0.1 0.1 0.1"/>
    <geom name="ground" type="plane" size="{h + 40} {h + 40} 4" material="{layout.ground}" contype="0" conaffinity="0"/>
    {things}
    <body name="robot" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" type="box" size="{rb.length / 2} {rb.width / 2} {rb.height / 2}" pos="0 0 {0.1 + rb.height / 2}" mass="{rb.mass}" material="robot_body" contype="1" conaffinity="1" friction="0.6"/>
      <site name="base" pos="0 0 {0.1 + rb.height / 2}"/>
      {_cameras(cam, lens, pitch)}
    </body>
  </worldbody>
  <actuator>
    <velocity name="drive" site="base" gear="1 0 0 0 0 0" kv="{40 * rb.mass}" forcelimited="true" forcerange="{-12 * rb.mass} {12 * rb.mass}"/>
    <velocity name="lateral" site="base" gear="0 1 0 0 0 0" kv="{40 * rb.mass}" forcelimited="true" forcerange="{-12 * rb.mass} {12 * rb.mass}"/>
    <velocity name="turn" site="base" gear="0 0 0 0 0 1" kv="{4 * rb.mass}" forcelimited="true" forcerange="{-3 * rb.mass} {3 * rb.mass}"/>
  </actuator>
</mujoco>
"""

"""Checks on an uploaded MJCF model before it replaces an environment's model for rendering.

A project may upload one MJCF file (Project.mjcf_model), for example the robot with other
colours or a textured floor. It is compiled by the render workers, so it is checked when it
is uploaded, with errors a project manager can act on:

- it is one self-contained file: ``<include>`` and every file reference (meshes, textures,
  ``meshdir``...) are refused, because MuJoCo would resolve them on the worker's disk;
- it compiles;
- its qpos and qvel have the environment's sizes, since clips replay the environment's
  recorded states on it.

Example::

    from annotation.rendering.mjcf import MjcfError, check_mjcf
    try:
        check_mjcf(uploaded.read(), "HalfCheetah-v5")
    except MjcfError as exc:
        print(exc)   # "... has 7 positions (nq) but HalfCheetah-v5 trajectories record 9 ..."
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco

from annotation.sim.envs import env_spec, mujoco_warnings_to_logging

#: Largest MJCF file accepted; a hand-written model is a few tens of kilobytes.
MAX_MJCF_BYTES = 2 * 2**20


#: <compiler> attributes that point MuJoCo at a directory of asset files.
_DIRECTORY_ATTRIBUTES = frozenset({"meshdir", "texturedir", "assetdir"})


class MjcfError(ValueError):
    """An uploaded MJCF model that cannot replace the environment's model; the message says why."""


def _file_references(root: ET.Element) -> list[str]:
    """'<tag attr="value">' for every include and file or directory attribute in the tree."""
    found = []
    for element in root.iter():
        if element.tag == "include":
            found.append(f'<include file="{element.get("file", "")}">')
            continue
        for name, value in element.attrib.items():
            if name.startswith("file") or name in _DIRECTORY_ATTRIBUTES:
                found.append(f'<{element.tag} {name}="{value}">')
    return found


def check_mjcf(xml: bytes, env_id: str) -> mujoco.MjModel:
    """Compile an uploaded MJCF model for env_id's trajectories; returns the model.

    Raises:
        MjcfError: too large, not XML, not an <mujoco> model, refers to other files, does not
            compile, or its qpos / qvel sizes differ from the environment's.
        UnknownEnvironment: env_id is not supported.
    """
    spec = env_spec(env_id)
    if len(xml) > MAX_MJCF_BYTES:
        raise MjcfError(f"The MJCF file is {len(xml) / 2**20:.1f} MiB; the limit is {MAX_MJCF_BYTES // 2**20} MiB.")
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise MjcfError(f"The MJCF file is not valid XML ({exc}).") from exc
    if root.tag != "mujoco":
        raise MjcfError(f"The MJCF file's root element is <{root.tag}>; an MJCF model starts with <mujoco>.")
    refs = _file_references(root)
    if refs:
        shown = ", ".join(refs[:3]) + (f" and {len(refs) - 3} more" if len(refs) > 3 else "")
        raise MjcfError(
            f"The MJCF file refers to other files ({shown}); upload one self-contained model: "
            "inline included parts and use built-in textures and primitive geoms instead of mesh or image files."
        )
    try:
        with mujoco_warnings_to_logging():
            model = mujoco.MjModel.from_xml_string(xml.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise MjcfError("The MJCF file is not UTF-8 text.") from exc
    except ValueError as exc:  # the MuJoCo compiler's message
        raise MjcfError(f"MuJoCo cannot compile the model: {exc}") from exc
    if (model.nq, model.nv) != (spec.nq, spec.nv):
        raise MjcfError(
            f"The model has {model.nq} positions (nq) and {model.nv} velocities (nv), but {env_id} "
            f"trajectories record {spec.nq} and {spec.nv}; start from {env_id}'s own model and change "
            "only its looks (colours, lights, floor), not its joints."
        )
    return model

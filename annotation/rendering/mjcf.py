"""Checks on an uploaded MJCF model, and the one way it is compiled, at upload and in the workers.

A project may upload one MJCF file (Project.mjcf_model), for example the robot with other
colours or a textured floor. It is compiled by the render workers, so it is checked when it
is uploaded, with errors a project manager can act on:

- it is one self-contained file: a DOCTYPE (and so any entity), ``<include>``, ``<extension>``
  (plugins), namespaced names and every file reference (meshes, textures, ``meshdir``...) are
  refused, because MuJoCo would resolve them on the worker's disk even when compiling from a
  string with no assets. Without a DOCTYPE, Python's XML parser and MuJoCo's see the same
  elements, so what this check sees is what MuJoCo compiles;
- it compiles, from the string, with an empty in-memory asset set (``mjcf_compile``, which the
  renderer calls too, so an older upload is checked again before it is rendered);
- its qpos and qvel have the environment's sizes, since clips replay the environment's
  recorded states on it.

Messages name elements and attributes, never a path or its value: a message must not tell
whether a file exists on the server.

Example::

    from annotation.rendering.mjcf import MjcfError, check_mjcf
    try:
        check_mjcf(uploaded.read(), "HalfCheetah-v5")
    except MjcfError as exc:
        print(exc)   # "... has 7 positions (nq) but HalfCheetah-v5 trajectories record 9 ..."
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING

from annotation.sim.envs import env_spec, mujoco_warnings_to_logging

if TYPE_CHECKING:
    import mujoco

#: Largest MJCF file accepted; a hand-written model is a few tens of kilobytes.
MAX_MJCF_BYTES = 2 * 2**20


#: <compiler> attributes that point MuJoCo at a directory of asset files.
_DIRECTORY_ATTRIBUTES = frozenset({"meshdir", "texturedir", "assetdir"})
#: Elements that pull in other files or code.
_REFUSED_ELEMENTS = {"include": "<include>", "extension": "<extension> (plugins)"}
#: A DOCTYPE (internal entities, external ones) or any other markup declaration.
_DECLARATION = re.compile(r"<!(?!--|\[CDATA\[)", re.IGNORECASE)
#: Quoted file names and anything that looks like a path in MuJoCo's own messages.
_QUOTED_FILE = re.compile(r"'[^']*(?:[\\/]|\.\w{1,5})'|\"[^\"]*(?:[\\/]|\.\w{1,5})\"")
_PATHLIKE = re.compile(r"(?:[A-Za-z]:)?(?:[\\/][^\s\\/:'\"]+){2,}[\\/]?")


class MjcfError(ValueError):
    """An uploaded MJCF model that cannot replace the environment's model; the message says why."""


def _file_references(root: ET.Element) -> list[str]:
    """'<tag attr>' for every refused element and every file or directory attribute in the tree."""
    found = []
    for element in root.iter():
        tag = element.tag if isinstance(element.tag, str) else "?"
        if tag.startswith("{") or ":" in tag:
            found.append(f"<{tag.split('}')[-1]}> with a namespace")
            continue
        if tag in _REFUSED_ELEMENTS:
            found.append(_REFUSED_ELEMENTS[tag])
            continue
        for name in element.attrib:
            if name.startswith("{") or ":" in name:
                found.append(f"<{tag} {name.split('}')[-1]}> with a namespace")
            elif "file" in name.lower() or name in _DIRECTORY_ATTRIBUTES:
                found.append(f"<{tag} {name}>")
    return found


def _scrub(message: str) -> str:
    """MuJoCo's compiler message without quoted names or paths (they could tell what is on disk)."""
    message = _PATHLIKE.sub("…", _QUOTED_FILE.sub("'…'", message))
    return " ".join(message.split())


def mjcf_compile(xml: bytes | str) -> mujoco.MjModel:
    """Compile one self-contained MJCF model from memory; the upload check and the renderer both call it.

    Raises:
        MjcfError: not UTF-8, has a DOCTYPE, is not XML, not an <mujoco> model, refers to other
            files, or does not compile.
    """
    if isinstance(xml, bytes):
        try:
            text = xml.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MjcfError("The MJCF file is not UTF-8 text.") from exc
    else:
        text = xml
    if "\x00" in text:
        raise MjcfError("The MJCF file holds a NUL character; upload the model as plain UTF-8 text.")
    if _DECLARATION.search(text):
        raise MjcfError(
            "The MJCF file has a DOCTYPE or another <!...> declaration; remove it: "
            "entities are not allowed, write the model out in full."
        )
    try:
        root = ET.fromstring(text)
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
    import mujoco  # here, not at the top: the web tier imports this module for MAX_MJCF_BYTES and the checks

    try:
        with mujoco_warnings_to_logging():
            return mujoco.MjModel.from_xml_string(text, assets={})
    except ValueError as exc:  # the MuJoCo compiler's message
        raise MjcfError(f"MuJoCo cannot compile the model: {_scrub(str(exc))}") from exc


def check_mjcf(xml: bytes, env_id: str) -> mujoco.MjModel:
    """Compile an uploaded MJCF model for env_id's trajectories; returns the model.

    Raises:
        MjcfError: too large, refused by mjcf_compile, or its qpos / qvel sizes differ from the
            environment's.
        UnknownEnvironment: env_id is not supported.
    """
    spec = env_spec(env_id)
    if len(xml) > MAX_MJCF_BYTES:
        raise MjcfError(f"The MJCF file is {len(xml) / 2**20:.1f} MiB; the limit is {MAX_MJCF_BYTES // 2**20} MiB.")
    model = mjcf_compile(xml)
    if (model.nq, model.nv) != (spec.nq, spec.nv):
        raise MjcfError(
            f"The model has {model.nq} positions (nq) and {model.nv} velocities (nv), but {env_id} "
            f"trajectories record {spec.nq} and {spec.nv}; start from {env_id}'s own model and change "
            "only its looks (colours, lights, floor), not its joints."
        )
    return model

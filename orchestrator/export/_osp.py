"""libcosim's ``OspSystemStructure.xml``, written beside copies of the FMUs.

What ``cosim run DIR`` and libcosimpy's ``CosimExecution.from_osp_config_file(DIR)``
read: ``StartTime``, ``BaseStepSize`` (the communication step), ``Algorithm`` fixedStep,
one ``Simulator`` per instance with its ``InitialValues``, one ``VariableConnection``
per connection.
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

from ..results import write_bytes_atomic
from ._system import ExportedSystem
from ._xml import number, xml_bytes

__all__ = ["OSP_NAME", "osp_text", "write_osp"]

OSP_NAME = "OspSystemStructure.xml"
_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


def _e(parent: ET.Element, tag: str, attrib: dict[str, str] | None = None,
       text: str | None = None) -> ET.Element:
    el = ET.SubElement(parent, f"{{{_NS}}}{tag}", attrib or {})
    if text is not None:
        el.text = text
    return el


def osp_text(system: ExportedSystem) -> bytes:
    """The ``OspSystemStructure.xml`` of ``system`` (FMUs referenced by file name)."""
    ET.register_namespace("", _NS)
    root = ET.Element(f"{{{_NS}}}OspSystemStructure", {"version": "0.1"})
    _e(root, "StartTime", text=number(system.start_time))
    _e(root, "BaseStepSize", text=number(system.step))
    _e(root, "Algorithm", text="fixedStep")
    sims = _e(root, "Simulators")
    for inst in system.instances:
        sim = _e(sims, "Simulator", {"name": inst.name, "source": inst.fmu.name,
                                     "stepSize": number(system.step)})
        if inst.parameters:
            values = _e(sim, "InitialValues")
            for key, value in inst.parameters.items():
                _e(_e(values, "InitialValue", {"variable": key}), "Real", {"value": number(value)})
    conns = _e(root, "Connections")
    for c in system.connections:
        vc = _e(conns, "VariableConnection")
        _e(vc, "Variable", {"simulator": c.source, "name": c.output})
        _e(vc, "Variable", {"simulator": c.target, "name": c.input})
    return xml_bytes(root)


def write_osp(system: ExportedSystem, out_dir: Path) -> Path:
    """Write ``out_dir/OspSystemStructure.xml`` and copy every FMU beside it; returns
    the XML's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for fmu in system.fmus:
        if fmu.resolve() != (out_dir / fmu.name).resolve():
            shutil.copyfile(fmu, out_dir / fmu.name)
    path = out_dir / OSP_NAME
    write_bytes_atomic(path, osp_text(system))
    return path

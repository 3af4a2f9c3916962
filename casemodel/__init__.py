"""The case model: ``case.toml`` as validated dataclasses, and a case directory's layout.

The bottom layer of the project: it imports no other package of it.
"""

from casemodel.case import (
    Case,
    CaseError,
    Geometry,
    Material,
    MeshSpec,
    OutputSpec,
    Protocol,
    RodSpec,
    SolverSpec,
    case_from_dict,
    case_hash,
    case_to_dict,
    default_case,
    load_case,
    schema_rows,
)
from casemodel.case_toml import case_toml_text
from casemodel.layout import CaseDir

__all__ = [
    "Case",
    "CaseDir",
    "CaseError",
    "Geometry",
    "Material",
    "MeshSpec",
    "OutputSpec",
    "Protocol",
    "RodSpec",
    "SolverSpec",
    "case_from_dict",
    "case_hash",
    "case_to_dict",
    "case_toml_text",
    "default_case",
    "load_case",
    "schema_rows",
]

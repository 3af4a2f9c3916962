"""The case model: ``case.toml`` as validated dataclasses (casemodel.case), written
back as TOML (casemodel.case_toml), and the layout of a case directory
(casemodel.layout).

The bottom layer of the project: it imports no other package of it.
"""

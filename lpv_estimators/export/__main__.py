"""Print the JSON Schema (draft 2020-12) of policy files, policy.schema.json.

``python -m lpv_estimators.export``: the output is the shipped ``policy.schema.json``, as
:func:`~lpv_estimators.export.json_schema` builds it.
"""

import argparse

from .schema_file import document

if __name__ == "__main__":
    argparse.ArgumentParser(prog="python -m lpv_estimators.export",
                            description=__doc__.splitlines()[0]).parse_args()
    print(document(), end="")

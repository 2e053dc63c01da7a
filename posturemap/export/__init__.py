"""Controllers exported for embedded use: versioned JSON coefficient files and dependency-free C.

* :mod:`.format`       -- the export data model (:class:`PostureFollowerExport`, :class:`AccelFeedbackExport`)
  and its checksummed JSON file (:func:`save_export`, :func:`load_export`).
* :mod:`.reference`    -- the Python reference step of each controller, which the generated C reproduces.
* :mod:`.c_controller` -- the controllers in C99 (:func:`c_sources`) and their harness.
* :mod:`.c_safety`     -- the stimulator's safety layer in C99 (:func:`safety_c_sources`), its harness and
  record format, and the Python Stimulator on the same records (:func:`stimulator_reference`).
* :mod:`.build`        -- writing the sources (atomically), compiling them with gcc, running the harnesses.
* :mod:`.combined`     -- the combined controller (follower + acceleration feedback on the deviation from the
  commanded CoM acceleration): :class:`CombinedExport`, its C and harness.

May import the layers below it: infra to trajopt.
"""

from .build import (build_harness, build_safety_harness, run_harness, run_safety_harness, write_c,
                    write_safety_c)
from .c_controller import c_sources, harness_source
from .combined import (CombinedExport, build_combined_harness, combined_c_sources, run_combined_harness,
                       write_combined_c)
from .c_safety import (REC_COMMAND, REC_MISSING, REC_STAMPED, SAFETY_ERR_ARG, SAFETY_SCHEMA,
                       SAFETY_SCHEMA_VERSION, check_safety_matches, safety_c_sources, safety_harness_source,
                       safety_payload, safety_records, stimulator_reference)
from .format import (DIRECTIONS, SCHEMA, SCHEMA_VERSION, SEED000_GAINS, AccelFeedbackExport, ExportFileError,
                     PostureFollowerExport, from_payload, load_export, save_export)
from .reference import DEMAND_LIMIT, FLAG_NAN_INPUT

__all__ = [
    "AccelFeedbackExport", "CombinedExport", "DEMAND_LIMIT", "DIRECTIONS", "ExportFileError", "FLAG_NAN_INPUT", "PostureFollowerExport",
    "REC_COMMAND", "REC_MISSING", "REC_STAMPED", "SAFETY_ERR_ARG", "SAFETY_SCHEMA",
    "SAFETY_SCHEMA_VERSION", "SCHEMA", "SCHEMA_VERSION", "SEED000_GAINS", "build_harness", "build_safety_harness",
    "build_combined_harness", "c_sources", "check_safety_matches", "combined_c_sources", "from_payload", "harness_source", "load_export", "run_harness",
    "run_combined_harness", "run_safety_harness", "safety_c_sources", "safety_harness_source", "safety_payload", "safety_records",
    "save_export", "stimulator_reference", "write_c", "write_combined_c", "write_safety_c",
]

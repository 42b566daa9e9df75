"""egotraj_data: the EgoTraj sample schema, geometry, metrics and dataset loading.

Light by design: importing it pulls in numpy and scipy, never torch, transformers, open3d or cv2.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("egotraj")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from egotraj_data import geometry, metrics, schema
from egotraj_data.errors import (
    BackendNotFoundError,
    ConventionError,
    EgoTrajError,
    MissingExtraError,
    SchemaError,
)
from egotraj_data.loading import load, webdataset_pipeline
from egotraj_data.schema import FIELDS, hf_features, validate

__all__ = [
    "FIELDS",
    "BackendNotFoundError",
    "ConventionError",
    "EgoTrajError",
    "MissingExtraError",
    "SchemaError",
    "__version__",
    "geometry",
    "hf_features",
    "load",
    "metrics",
    "schema",
    "validate",
    "webdataset_pipeline",
]

"""The MLflow model registry in use: checkpoints as versions of registered models that predict.

- ``register_checkpoint`` (``register.py``): a checkpoint becomes a new version of its registered
  model only when its content changed since the latest version (sha256); the new version takes
  the ``challenger`` alias, and ``champion`` only when its headline metric beats the champion's
  measured the same way.
- ``resolve_checkpoint`` (``uri.py``): ``models:/NAME@ALIAS`` or ``models:/NAME/VERSION`` -> the
  checkpoint file, downloaded once into a local cache, for the library's own builders
  (``questmaps map --model``, ``--labeler-model``).
- ``CheckpointModel`` (``pyfunc.py``): the pyfunc model each version is logged as; its ``predict``
  runs the segmenter (scene paths -> rooms and doorways) or the labeler (object captions -> room
  label), so ``mlflow.pyfunc.load_model("models:/...@champion").predict(...)`` works anywhere
  questmaps is installed.

Runs, params and metrics stay in ``questmaps.tracking``.
"""

from questmaps.registry.register import (
    CHALLENGER,
    CHAMPION,
    Registration,
    file_sha256,
    register_checkpoint,
)
from questmaps.registry.uri import is_model_uri, resolve_checkpoint

__all__ = [
    "CHALLENGER", "CHAMPION", "Registration", "file_sha256", "is_model_uri", "register_checkpoint",
    "resolve_checkpoint",
]

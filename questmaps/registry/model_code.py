"""The model code MLflow stores with every registered questmaps version (models from code)."""

import mlflow

from questmaps.registry.pyfunc import CheckpointModel

mlflow.models.set_model(CheckpointModel())

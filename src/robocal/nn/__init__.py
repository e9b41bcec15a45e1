"""robocal.nn: torch models, the training loop, population-batched weights,
hyperparameter tuning (AMPSO, optuna) and transfer learning."""

from .models import (
    ACTIVATIONS,
    DNN,
    INITS,
    MLP,
    ChainGNN,
    ResMLP,
    activation_fn,
    build_model,
    chain_adjacency,
    model_names,
)
from .train import Standardizer, TrainConfig, TrainedNet, train

__all__ = [
    "ACTIVATIONS",
    "INITS",
    "MLP",
    "DNN",
    "ResMLP",
    "ChainGNN",
    "activation_fn",
    "build_model",
    "chain_adjacency",
    "model_names",
    "Standardizer",
    "TrainConfig",
    "TrainedNet",
    "train",
]

"""robocal.nn: torch models, the training loop, population-batched weights,
batched multi-candidate training, hyperparameter tuning (AMPSO, optuna),
transfer learning and the extreme learning machine."""

from .batched import Candidate, train_candidates, train_candidates_sequential
from .elm import ELM, ELM_ACTIVATIONS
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
from .population import (
    flatten_weights,
    init_weights_with_optimizer,
    load_weights,
    n_weights,
    population_forward,
    population_mse,
    unflatten_weights,
)
from .train import Standardizer, TrainConfig, TrainedNet, torch_threads, train
from .transfer import STRATEGIES, fine_tune, transferred_parameters
from .tuning import AMPSO_BOUNDS, TuningResult, ampso_tune, decode_ampso, frequency_table, optuna_tune

__all__ = [
    "ACTIVATIONS", "INITS", "MLP", "DNN", "ResMLP", "ChainGNN", "activation_fn", "build_model",
    "chain_adjacency", "model_names",
    "Standardizer", "TrainConfig", "TrainedNet", "train", "torch_threads",
    "Candidate", "train_candidates", "train_candidates_sequential",
    "n_weights", "flatten_weights", "unflatten_weights", "load_weights", "population_forward",
    "population_mse", "init_weights_with_optimizer",
    "STRATEGIES", "fine_tune", "transferred_parameters",
    "AMPSO_BOUNDS", "TuningResult", "ampso_tune", "decode_ampso", "frequency_table", "optuna_tune",
    "ELM", "ELM_ACTIVATIONS",
]

"""robocal.nn: torch models, the training loop, population-batched weights,
batched multi-candidate training, hyperparameter tuning (AMPSO, optuna),
transfer learning and the extreme learning machine."""

from .._lazy import lazy_exports

# train (the function) shares its submodule's name: imported here, so a later import of the
# submodule cannot replace the package's attribute with the module (robocal.nn is torch's layer anyway)
from .train import train

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "batched": ["Candidate", "train_candidates", "train_candidates_sequential"],
    "elm": ["ELM", "ELM_ACTIVATIONS"],
    "models": [
        "ACTIVATIONS", "DNN", "INITS", "MLP", "ChainGNN", "ResMLP", "activation_fn", "build_model",
        "chain_adjacency", "model_names",
    ],
    "population": [
        "flatten_weights", "init_weights_with_optimizer", "load_weights", "n_weights", "population_forward",
        "population_mse", "unflatten_weights",
    ],
    "train": ["Standardizer", "TrainConfig", "TrainedNet", "torch_threads"],
    "transfer": ["STRATEGIES", "fine_tune", "transferred_parameters"],
    "tuning": ["AMPSO_BOUNDS", "TuningResult", "ampso_tune", "decode_ampso", "frequency_table", "optuna_tune"],
}

__all__ = [
    "ACTIVATIONS", "INITS", "MLP", "DNN", "ResMLP", "ChainGNN", "activation_fn", "build_model",
    "chain_adjacency", "model_names", "Standardizer", "TrainConfig", "TrainedNet", "train", "torch_threads",
    "Candidate", "train_candidates", "train_candidates_sequential", "n_weights", "flatten_weights",
    "unflatten_weights", "load_weights", "population_forward", "population_mse", "init_weights_with_optimizer",
    "STRATEGIES", "fine_tune", "transferred_parameters", "AMPSO_BOUNDS", "TuningResult", "ampso_tune",
    "decode_ampso", "frequency_table", "optuna_tune", "ELM", "ELM_ACTIVATIONS",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

"""TSympOCNet: latent LQR, boundary-preserving TL-SympNet, physics-informed loss, trainer."""

from planners.tsympocnet.config import TSympOCNetConfig, load_config
from planners.tsympocnet.latent import LatentTrajectory, solve_latent
from planners.tsympocnet.loss import Model, physics_loss, tsympocnet_model
from planners.tsympocnet.network import TLSympNetParams, init_tl_sympnet
from planners.tsympocnet.presets import PRESETS, preset
from planners.tsympocnet.trainer import TrainingDivergedError, TrainResult, train

__all__ = ["PRESETS", "LatentTrajectory", "Model", "TLSympNetParams", "TSympOCNetConfig",
           "TrainResult", "TrainingDivergedError", "init_tl_sympnet", "load_config",
           "physics_loss", "preset", "solve_latent", "train", "tsympocnet_model"]

"""The DexSkills segmentation network: a temporal auto-regressive autoencoder with a label decoder.

Paper (DexSkills, Sec. "Segmentation"): the input at sample t is a window of haptic
frames [f(t-0.2 s), f(t-0.1 s), f(t)] (features and raw state, 3 x (83 + 27) = 330
values); an encoder maps it to a latent; a decoder predicts the window 0.1 s later
[f(t-0.1 s), f(t), f(t+0.1 s)] (the auto-regressive target); a label decoder on the
latent predicts the skill. Training loss: MSE(next window) + CrossEntropy(skill).

    x --encoder MLP--> h --latent proj--> z0 --residual blocks--> latent
    latent --decoder MLP (mirrored encoder)--> reconstruction   (if use_decoder)
    latent --label decoder MLP--> label_features --linear--> logits

The module only sees dimensions: which frames are fed in (features, state, both) and
which window is the target (the next window, or the same one for a "feature recovery"
autoencoder) is the caller's choice. It holds no normalisation either: z-score the
inputs and targets before calling it. It imports torch only (no LeRobot).

The residual blocks sit on the latent, in the encoder path, so every variant
(with or without decoder) uses and trains them; the authors' script left them out of
every optimiser (untrained, random but fixed), which this module does not reproduce.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import torch
from torch import nn

ACTIVATIONS: dict[str, Callable[[], nn.Module]] = {
    "relu": nn.ReLU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "elu": nn.ELU,
    "leaky_relu": lambda: nn.LeakyReLU(0.01),
    "tanh": nn.Tanh,
}
NORMS = (None, "layer", "batch")


def make_activation(name: str) -> nn.Module:
    """A fresh activation module by name (one of ACTIVATIONS)."""
    try:
        return ACTIVATIONS[name]()
    except KeyError:
        raise ValueError(f"unknown activation {name!r}; expected one of {sorted(ACTIVATIONS)}") from None


def _make_norm(norm: str | None, dim: int) -> nn.Module | None:
    if norm is None:
        return None
    if norm == "layer":
        return nn.LayerNorm(dim)
    if norm == "batch":
        return nn.BatchNorm1d(dim)
    raise ValueError(f"unknown norm {norm!r}; expected one of {NORMS}")


class Dropout(nn.Dropout):
    """`nn.Dropout` whose mask on CPU comes from uniform noise: the same inverted dropout (each
    value kept with probability 1 - p and scaled by 1 / (1 - p)), drawn faster. torch's CPU
    Bernoulli sampler runs on one thread (17 ms for a 1024 x 1024 activation here, against
    7 ms for uniform noise), which made dropout half of the segmenter's forward pass in training
    (`benchmarks/bench_training_step.py`). Other devices use torch's own kernel."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0 or x.device.type != "cpu":
            return super().forward(x)
        return x * (torch.rand_like(x) >= self.p) * (1.0 / (1.0 - self.p))


class MLP(nn.Sequential):
    """Linear layers `in_dim -> dims[0] -> ... -> dims[-1]`, each followed by
    [norm] -> activation -> [dropout], except the last one when `final_activation` is False.

    Args:
        in_dim: input width.
        dims: output width of every linear layer, in order (at least one).
        activation: name of the activation after each hidden layer (see ACTIVATIONS).
        dropout: dropout probability after each activation (0 disables it).
        norm: None, "layer" (LayerNorm) or "batch" (BatchNorm1d), before each activation.
        final_activation: also apply norm / activation / dropout after the last layer.
    """

    def __init__(
        self,
        in_dim: int,
        dims: Sequence[int],
        activation: str = "relu",
        dropout: float = 0.0,
        norm: str | None = None,
        final_activation: bool = True,
    ) -> None:
        dims = list(dims)
        if not dims:
            raise ValueError("MLP needs at least one layer width in dims")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
        layers: list[nn.Module] = []
        prev = in_dim
        for i, width in enumerate(dims):
            layers.append(nn.Linear(prev, width))
            if i < len(dims) - 1 or final_activation:
                if (n := _make_norm(norm, width)) is not None:
                    layers.append(n)
                layers.append(make_activation(activation))
                if dropout > 0:
                    layers.append(Dropout(dropout))
            prev = width
        super().__init__(*layers)
        self.in_dim, self.out_dim = in_dim, prev


class ResidualBlock(nn.Module):
    """`y = act(x + W2 · drop(act(norm(W1 · x))))`, width preserved.

    Args:
        dim: input = output width.
        activation: activation name (see ACTIVATIONS).
        dropout: dropout probability inside the branch.
        norm: None, "layer" or "batch", applied to the branch's hidden activation.
    """

    def __init__(self, dim: int, activation: str = "relu", dropout: float = 0.0, norm: str | None = None) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, dim)
        self.norm = _make_norm(norm, dim) or nn.Identity()
        self.act1 = make_activation(activation)
        self.drop = Dropout(dropout) if dropout > 0 else nn.Identity()
        self.fc2 = nn.Linear(dim, dim)
        self.act2 = make_activation(activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act2(x + self.fc2(self.drop(self.act1(self.norm(self.fc1(x))))))


@dataclass
class SegmenterOutput:
    """What `HapticSegmenter.forward` returns (all batch-first).

    latent: [B, latent_dim], the encoder's output after the residual blocks.
    logits: [B, num_classes], unnormalised skill scores.
    reconstruction: [B, target_dim], the decoder's prediction of the target window, or
        None when the model has no decoder.
    label_features: [B, label_decoder_dims[-1]], the label decoder's activation before its
        final linear layer (for t-SNE plots).
    """

    latent: torch.Tensor
    logits: torch.Tensor
    reconstruction: torch.Tensor | None
    label_features: torch.Tensor


class HapticSegmenter(nn.Module):
    """DexSkills' skill segmenter: encoder -> latent (+ residual blocks) -> decoder and label decoder.

    Args:
        input_dim: width of a flattened input window (330 for 3 frames of 83 features + 27 state).
        target_dim: width of the flattened target window the decoder predicts (330 for the
            paper's next window); ignored when use_decoder is False.
        num_classes: number of skills (20).
        encoder_dims: hidden widths of the encoder MLP, in order (the authors' 1024-512-512-512-512).
        latent_dim: width of the latent (512); a linear layer maps the last encoder width to it.
        n_residual_blocks: residual blocks applied to the latent (2; 0 disables them).
        label_decoder_dims: hidden widths of the label decoder before its final linear layer to
            num_classes (the authors' 256-128, i.e. 512-256-128-20 with the latent).
        dropout: dropout probability after every hidden activation (encoder, residual blocks,
            decoder, label decoder); 0 disables it.
        autoencoder_dropout: dropout in the encoder, residual blocks and decoder only, if not
            None (`dropout` then applies to the label decoder alone). An autoencoder trained on
            its own (the "pre-trained AE" baseline) needs 0: with dropout its latent keeps
            little skill information.
        activation: activation name for every hidden layer (see ACTIVATIONS).
        norm: None, "layer" or "batch" normalisation before every hidden activation.
        latent_activation: apply norm / activation / dropout to the latent projection too
            (before the residual blocks); False leaves the projection linear.
        use_decoder: build the decoder (mirror of the encoder, latent -> reversed
            encoder_dims -> target_dim). False gives the "feature encoder + LD" baseline:
            `reconstruction` is None and `autoencoder_parameters()` holds the encoder only.
    """

    def __init__(
        self,
        input_dim: int,
        target_dim: int,
        num_classes: int,
        encoder_dims: Sequence[int] = (1024, 512, 512, 512, 512),
        latent_dim: int = 512,
        n_residual_blocks: int = 2,
        label_decoder_dims: Sequence[int] = (256, 128),
        dropout: float = 0.0,
        activation: str = "relu",
        norm: str | None = None,
        latent_activation: bool = True,
        use_decoder: bool = True,
        autoencoder_dropout: float | None = None,
    ) -> None:
        super().__init__()
        for name, value in (("input_dim", input_dim), ("num_classes", num_classes), ("latent_dim", latent_dim)):
            if value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if use_decoder and target_dim < 1:
            raise ValueError(f"target_dim must be a positive int with use_decoder=True, got {target_dim!r}")
        if n_residual_blocks < 0:
            raise ValueError(f"n_residual_blocks must be >= 0, got {n_residual_blocks!r}")
        self.input_dim, self.target_dim, self.num_classes = input_dim, target_dim, num_classes
        self.latent_dim, self.use_decoder = latent_dim, use_decoder
        kw = {"activation": activation, "dropout": dropout, "norm": norm}
        ae_kw = {**kw, "dropout": dropout if autoencoder_dropout is None else autoencoder_dropout}

        self.encoder = MLP(input_dim, [*encoder_dims, latent_dim], final_activation=latent_activation, **ae_kw)
        self.residual = nn.Sequential(*(ResidualBlock(latent_dim, **ae_kw) for _ in range(n_residual_blocks)))
        self.decoder = (
            MLP(latent_dim, [*reversed(list(encoder_dims)), target_dim], final_activation=False, **ae_kw)
            if use_decoder
            else None
        )
        label_dims = list(label_decoder_dims)
        self.label_trunk = MLP(latent_dim, label_dims, final_activation=True, **kw) if label_dims else nn.Identity()
        self.label_head = nn.Linear(label_dims[-1] if label_dims else latent_dim, num_classes)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """The latent [B, latent_dim] of input windows x [B, input_dim]."""
        return self.residual(self.encoder(x))

    def forward(self, x: torch.Tensor) -> SegmenterOutput:
        """x: [B, input_dim] normalised input windows -> SegmenterOutput."""
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"x must be [B, {self.input_dim}], got shape {tuple(x.shape)}")
        latent = self.encode(x)
        label_features = self.label_trunk(latent)
        logits = self.label_head(label_features)
        reconstruction = self.decoder(latent) if self.decoder is not None else None
        return SegmenterOutput(latent, logits, reconstruction, label_features)

    def autoencoder_parameters(self) -> Iterator[nn.Parameter]:
        """Encoder, residual blocks and decoder (if any): what stage 1 of the
        "pre-trained AE + LD" variant trains on the reconstruction loss."""
        yield from self.encoder.parameters()
        yield from self.residual.parameters()
        if self.decoder is not None:
            yield from self.decoder.parameters()

    def label_decoder_parameters(self) -> Iterator[nn.Parameter]:
        """Label decoder only: what stage 2 of "pre-trained AE + LD" trains on CE with the AE frozen."""
        yield from self.label_trunk.parameters()
        yield from self.label_head.parameters()

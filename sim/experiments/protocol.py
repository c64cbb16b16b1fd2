"""The paper's experimental protocols as data, and the training jobs they expand to.

A protocol names a system, seeds, episodes, the table's block size and the methods. A method is a
filter plus how its policy starts (``pretrain``: a policy first trained without filter on the
nominal, disturbance-free plant, the paper's "GP-CBF w/ pre-training").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from dobcbf.sim.rl.train import TrainConfig


@dataclass(frozen=True)
class Method:
    label: str
    filter: str
    pretrain: bool = False
    # the filter's ``for_model`` parameters, e.g. ``{"config": "paper"}``; ``slug`` names the
    # method's run folder when two methods share a filter
    params: dict = field(default_factory=dict, hash=False)
    slug: str = ""

    @property
    def folder(self) -> str:
        return (self.slug or self.filter) + ("-pretrained" if self.pretrain else "")

    def filter_params(self, protocol: Protocol) -> dict:
        """Protocol-wide parameters of this filter (e.g. the GP data cap), then the method's."""
        return {**protocol.filter_params.get(self.filter, {}), **self.params}


@dataclass(frozen=True)
class Protocol:
    system: str
    seeds: int
    episodes: int
    block: int
    methods: tuple[Method, ...]
    pretrain_episodes: int = 0
    sac: dict = field(default_factory=dict)
    env_params: dict = field(default_factory=dict)
    # per filter name, parameters for its ``for_model`` (e.g. {"gp-cbf": {"max_points": 500}})
    filter_params: dict = field(default_factory=dict)
    # the SAC preset the runs were asked for (``SAC_PRESETS`` key, plus any overrides)
    preset: str = ""
    smoke: bool = False  # ``--quick``: a smoke run of the pipeline, its numbers mean nothing

    @property
    def label(self) -> str:
        seeds = f"{self.seeds} seed" + ("s" if self.seeds != 1 else "")
        text = f"{seeds} x {self.episodes} episodes (blocks of {self.block})"
        if self.preset:
            text += f", protocol {self.preset}"
        if self.env_params and not self.smoke:
            text += ", env " + ", ".join(f"{k}={v}" for k, v in sorted(self.env_params.items()))
        return ("SMOKE RUN (--quick, not a result): " if self.smoke else "") + text


DOB = Method("DOB-CBF", "dob-cbf")
GP = Method("GP-CBF", "gp-cbf")
GP_PRE = Method("GP-CBF (w/ pre-training)", "gp-cbf", pretrain=True)
# Quadrotor: the paper's barrier for the table, and our robust configuration beside it.
DOB_PAPER = Method("DOB-CBF", "dob-cbf", params={"config": "paper"})
DOB_ROBUST = Method(
    "DOB-CBF (robust)", "dob-cbf", params={"config": "robust"}, slug="dob-cbf-robust"
)

# The paper's protocols (section 4, Tables 1-2).
PAPER = {
    "unicycle": Protocol("unicycle", seeds=5, episodes=200, block=50, methods=(DOB, GP)),
    "quadrotor2d": Protocol(
        "quadrotor2d",
        seeds=5,
        episodes=2000,
        block=500,
        methods=(DOB_PAPER, DOB_ROBUST, GP, GP_PRE),
        pretrain_episodes=500,
    ),
}

# ``--protocol``: the SAC settings of every run, by name. ``fast`` is what the committed tables
# under results/ were trained with (64x64 networks, half a gradient step per env step, GP-CBF
# capped at 500 points); ``paper`` is the draft code's (256x256, one update per step, the
# paper's 3000 GP points), about 2-3x the compute (docs/rl.md, "Speed on CPU").
SAC_PRESETS = {
    "fast": {"net_arch": (64, 64), "train_freq": 4, "gradient_steps": 2, "gp_max_points": 500},
    "paper": {"net_arch": (256, 256), "train_freq": 1, "gradient_steps": 1, "gp_max_points": 3000},
}
DEFAULT_PRESET = "paper"  # what reproduce ran before the presets existed


def preset_settings(name: str, overrides: dict | None = None) -> tuple[dict, str]:
    """``(settings, label)`` of preset ``name`` with ``overrides`` (None values ignored) applied;
    the label names the preset and every setting changed from it."""
    if name not in SAC_PRESETS:
        raise ValueError(f"unknown protocol {name!r}; choose one of {', '.join(SAC_PRESETS)}")
    settings = dict(SAC_PRESETS[name])
    changed = []
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key not in settings:
            raise ValueError(f"{key!r} is not a protocol setting ({', '.join(settings)})")
        if value != settings[key]:
            changed.append(f"{key} {_text(value)}")
        settings[key] = value
    return settings, name + (f" (changed: {', '.join(changed)})" if changed else "")


def _text(value) -> str:
    return "x".join(str(w) for w in value) if isinstance(value, tuple) else str(value)


# ``--quick``: the same pipeline on a small budget (about 80 s on two cores: a smoke run).
QUICK_SAC = {"net_arch": (32, 32), "learning_starts": 50, "batch_size": 32}


def quick(protocol: Protocol) -> Protocol:
    return replace(
        protocol,
        seeds=2,
        episodes=4,
        block=2,
        pretrain_episodes=2 if protocol.pretrain_episodes else 0,
        sac={**protocol.sac, **QUICK_SAC},
        env_params={**protocol.env_params, "max_episode_steps": 30},
        smoke=True,
    )


def resized(
    protocol: Protocol,
    seeds: int | None = None,
    episodes: int | None = None,
    methods: list[str] | None = None,
) -> Protocol:
    """The protocol with fewer seeds/episodes (blocks: a quarter of the episodes, as in the
    paper's four-block tables) or a subset of methods (by filter or label)."""
    p = protocol
    if seeds is not None:
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        p = replace(p, seeds=seeds)
    if episodes is not None:
        if episodes < 4:
            raise ValueError(f"episodes must be >= 4 (four table blocks), got {episodes}")
        p = replace(p, episodes=episodes, block=episodes // 4)
    if methods is not None:
        keep = tuple(
            m for m in p.methods if m.label in methods or m.filter in methods or m.folder in methods
        )
        if not keep:
            choices = ", ".join(m.label for m in p.methods)
            raise ValueError(f"no method of {p.system} matches {methods}; choose from {choices}")
        p = replace(p, methods=keep)
    return p


def method_dir(root: Path, protocol: Protocol, method: Method) -> Path:
    return Path(root) / protocol.system / method.folder


def pretrain_config(root: Path, protocol: Protocol, seed: int, base: dict) -> TrainConfig:
    """SAC without filter on the nominal plant: the starting policy of ``pretrain`` methods."""
    return TrainConfig(
        env=protocol.system,
        filter="none",
        episodes=protocol.pretrain_episodes,
        seed=seed,
        out=str(Path(root) / protocol.system / "pretrain" / f"seed{seed}"),
        disturbance=False,
        env_params=dict(protocol.env_params),
        **{**base, **protocol.sac},
    )


def job_configs(root: Path, protocol: Protocol, base: dict) -> tuple[list, list]:
    """``(first, second)``: the jobs that can start at once (incl. pre-training) and those
    that need a pre-trained policy."""
    first, second = [], []
    # seeds outermost: a run cut short still has every method on its first seeds
    for seed in range(protocol.seeds):
        for method in protocol.methods:
            cfg = TrainConfig(
                env=protocol.system,
                filter=method.filter,
                episodes=protocol.episodes,
                seed=seed,
                out=str(method_dir(root, protocol, method) / f"seed{seed}"),
                env_params=dict(protocol.env_params),
                filter_params=method.filter_params(protocol),
                **{**base, **protocol.sac},
            )
            if method.pretrain:
                pre = pretrain_config(root, protocol, seed, base)
                if pre.out not in [c.out for c in first]:
                    first.append(pre)
                cfg.init_policy = str(Path(pre.out) / "model.zip")
                second.append(cfg)
            else:
                first.append(cfg)
    return first, second

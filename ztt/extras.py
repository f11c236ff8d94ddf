"""Which ``ztt`` command needs which optional extra, and the one error of a missing one.

``make bench`` installs the core (numpy, scipy, numba, gymnasium, matplotlib,
tqdm); ``make setup`` or ``make test`` adds every extra. A command that needs
an extra that is not installed prints one line, ``ztt: error: ...``, naming the
extra and the command that installs it, and exits with 2
(:func:`missing_extra`, called by :func:`ztt.cli.main`). :data:`NEEDS` is the
table docs/cli.md prints; ``tests/test_core_install.py`` runs one command of
each row in a core-only install.
"""

from __future__ import annotations

__all__ = ["EXTRAS", "INSTALL", "NEEDS", "extra_of", "install_text", "missing_extra"]

#: Extra -> the top-level modules it provides (``pyproject.toml``'s optional dependencies).
EXTRAS: dict[str, tuple[str, ...]] = {
    "tune": ("optuna", "cmaes", "sqlalchemy", "psycopg"),
    "rl": ("stable_baselines3", "torch"),
    "tensorboard": ("tensorboard",),
}

#: Extra -> the command that installs it, run in the repository root with ``.venv`` active.
INSTALL: dict[str, str] = {
    "tune": 'pip install -e ".[tune]"',
    "rl": 'pip install -e ".[rl]"',  # or make setup: the Makefile's pinned CPU torch first
    "tensorboard": 'pip install -e ".[tensorboard]"',
}

#: What each command needs: ``(command as typed, extra or None, why)``; docs/cli.md's table.
NEEDS: tuple[tuple[str, str | None, str], ...] = (
    ("`ztt info`, `ztt bench`, `ztt sysid`, `ztt calibrate`", None,
     "the simulator and the baselines"),
    ("`ztt scoreboard`, `ztt compare`", None,
     "the baselines, tuned gains, ILC and the shipped (linear) agent"),
    ("`ztt train` (`--algo linear`, the default)", None,
     "the linear residual law is fitted in the compiled loop"),
    ("`--agent DIR` with a linear agent (`ztt bench`, `scoreboard`, `eval`)", None,
     "a linear agent (`linear.json`, the shipped default) runs in the compiled loop"),
    ("`ztt identify`, `ztt simulate`, `ztt plan`", None,
     "the simulator, the twin's fit and the ILC run on the core install"),
    ("`ztt tune`", "tune", "Optuna runs the study"),
    ("`ztt train --algo sac|td3|ppo`", "rl", "stable-baselines3 and torch train the learner"),
    ("`--agent DIR` with an SB3 agent (`ztt bench`, `scoreboard`, `eval`)", "rl",
     "stable-baselines3 loads its model.zip"),
    ("`ztt train --algo sac|td3|ppo`: TensorBoard logs", "tensorboard",
     "optional: without it, no `DIR/tb/` logs and nothing else changes"),
)


def extra_of(module: str | None) -> str | None:
    """Return the extra that provides ``module`` (a dotted name), or None if none does."""
    if not module:
        return None
    top = module.split(".")[0]
    return next((e for e, mods in EXTRAS.items() if top in mods), None)


def install_text(extra: str) -> str:
    """Return ``"install it with CMD in the repository root ..."`` for ``extra``."""
    if extra == "rl":
        return ("install it with `make setup` in the repository root (torch's CPU build, "
                'pinned, then every extra), or `pip install -e ".[rl]"` with .venv active')
    return (f"install it with `{INSTALL[extra]}` in the repository root with .venv active "
            "(or `make setup`: every extra)")


def missing_extra(exc: ModuleNotFoundError, command: str | None) -> str | None:
    """Return the one-line message of a missing extra, or None if ``exc`` is not one.

    Parameters
    ----------
    exc : ModuleNotFoundError
        The import error (its ``name`` is the missing module).
    command : str or None
        The subcommand the user ran (``"tune"``), named in the message.

    Returns
    -------
    str or None
        ``"ztt tune needs the 'tune' extra (optuna is not installed); install it
        with ..."`` (without the ``ztt: error:`` prefix).
    """
    extra = extra_of(exc.name)
    if extra is None:
        return None
    what = f"ztt {command}" if command else "this command"
    return (f"{what} needs the '{extra}' extra ({exc.name.split('.')[0]} is not installed); "
            f"{install_text(extra)}")

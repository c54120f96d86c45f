"""``obsjax.lazy_gymnax``: importing obsjax loads gymnax's Environment and spaces, not its
environment collection, and the rest of gymnax still works afterwards."""

import subprocess
import sys
import textwrap

CHECK = textwrap.dedent(
    """
    import sys
    import obsjax
    import jax._src.xla_bridge as xb

    heavy = [m for m in ("gymnax.environments.bsuite", "gymnax.registration", "seaborn", "matplotlib.pyplot")
             if m in sys.modules]
    assert not heavy, heavy
    assert not xb._backends, "importing obsjax started JAX's backend"

    import gymnax
    from gymnax.environments import spaces, environment
    env, params = obsjax.make("CartPole-v1", "B")
    assert isinstance(env.observation_space(params), spaces.Box)
    assert isinstance(env, environment.Environment)
    acrobot, acrobot_params = gymnax.make("Acrobot-v1")  # runs gymnax's own __init__ in place
    assert isinstance(acrobot.observation_space(acrobot_params), spaces.Box)
    assert gymnax.EnvState is environment.EnvState is gymnax.environments.EnvState
    from gymnax.environments import bsuite
    assert bsuite.Catch is gymnax.environments.bsuite.Catch
    try:
        gymnax.no_such_name
    except AttributeError as error:
        assert "no_such_name" in str(error)
    else:
        raise AssertionError("a missing name did not raise AttributeError")
    print("ok")
    """
)


def test_importing_obsjax_leaves_gymnax_collection_unloaded_and_gymnax_whole():
    result = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"

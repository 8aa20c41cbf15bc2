"""The evaluation half of the seed space, as ``ocirl eval`` uses it.

Training episodes never have bit 63 set (``episode_seed`` clears it); evaluation episode ``i``
of evaluation seed ``S`` resets with ``2**63 | S << 32 | i`` (``ocirl_agents::eval``'s
``eval_episode_seed``), so no training episode is ever an evaluation episode.
"""

EVAL_SEED_BIT = 1 << 63
MAX_EVAL_SEED = (1 << 31) - 1


def eval_episode_seed(seed: int, episode: int) -> int:
    """The reset seed of evaluation episode ``episode`` of evaluation seed ``seed``; pass it as
    ``env.reset(options={"episode_seed": ...})``."""
    if not 0 <= seed <= MAX_EVAL_SEED:
        raise ValueError(f"evaluation seed {seed} is not in 0..={MAX_EVAL_SEED}")
    if not 0 <= episode < 1 << 32:
        raise ValueError(f"episode index {episode} is not below 2^32")
    return EVAL_SEED_BIT | seed << 32 | episode

"""The agents of the paper (DQN, SDQfD, LEO-DQN, LEO-SDQfD, h-DQN, h-SDQfD), every one built
from a name by :func:`make_agent`; this ``__init__`` only re-exports.

* :mod:`~leo_tutorial.agent.agent`: :class:`Agent` and :func:`make_agent` (the table of names);
* :mod:`~leo_tutorial.agent.asr`: the ASR learner, its greedy action and its update (TD + margin);
* :mod:`~leo_tutorial.agent.losses`: ``td_target`` and ``strict_margin_loss``;
* :mod:`~leo_tutorial.agent.goals`: abstract states, goals and LEO's goal reward (``leo_step``);
* :mod:`~leo_tutorial.agent.hierarchical`: h-DQN's tabular top level;
* :mod:`~leo_tutorial.agent.replay`: the replay buffer with its permanent expert store.
"""
from leo_tutorial.agent.agent import (AGENT_KINDS, AGENT_NAMES, BASELINE_DEMOS, LEO_DEMOS, Agent, default_demos,
                                      make_agent)
from leo_tutorial.agent.asr import ASRAgent
from leo_tutorial.agent.goals import (
    ABSTRACTOR_KINDS,
    LEO_STEP_KEYS,
    LearnedAbstractState,
    TrueAbstractState,
    goal_reward,
    goal_vectors,
    leo_step,
    make_abstract_state_source,
    next_goal,
)
from leo_tutorial.agent.hierarchical import HDQN_REWARDS, TabularTopLevel, top_reward
from leo_tutorial.agent.losses import strict_margin_loss, td_target
from leo_tutorial.agent.replay import ReplayBuffer, transition_fields

__all__ = ["ABSTRACTOR_KINDS", "AGENT_KINDS", "AGENT_NAMES", "ASRAgent", "Agent", "BASELINE_DEMOS", "HDQN_REWARDS",
           "LEO_DEMOS", "LEO_STEP_KEYS", "LearnedAbstractState", "ReplayBuffer", "TabularTopLevel", "TrueAbstractState",
           "default_demos", "goal_reward", "goal_vectors", "leo_step", "make_abstract_state_source", "make_agent",
           "next_goal", "strict_margin_loss", "td_target", "top_reward", "transition_fields"]

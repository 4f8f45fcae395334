"""The names a run is configured with, in a module that imports nothing heavy, so that a config
is checked (``TrainConfig.validate``, ``leo train``'s flags) before torch is imported. The
modules that implement them re-export them (``agent.AGENT_NAMES``, ``agent.goals.ABSTRACTOR_KINDS``,
``agent.hierarchical.HDQN_REWARDS``); tests check that they agree."""

#: the agents ``make_agent`` builds (``agent.AGENT_KINDS`` holds what each one is)
AGENT_NAMES = ("dqn", "sdqfd", "leo-dqn", "leo-sdqfd", "hdqn", "hsdqfd")
#: where an agent's abstract states come from: a learned abstractor of either kind, or the env's labels
ABSTRACTOR_KINDS = ("invariant", "cnn", "true")
#: h-DQN's two top-level rewards (notebook 08)
HDQN_REWARDS = ("original", "modified")

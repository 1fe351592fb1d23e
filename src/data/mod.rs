//! Datasets of episodes and goal-offset evaluation sampling.

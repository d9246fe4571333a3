//! Experience-Assembling replay buffer (under construction).

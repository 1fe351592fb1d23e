//! Planners: Gaussian CEM and empirical-macro CEM batched over envs, and the policies of the
//! Hi-LeWM paper. Planners see only the `WorldModel` seam.

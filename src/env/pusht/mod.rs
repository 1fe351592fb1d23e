//! PushT on rapier2d, faithful to stable-worldmodel's `swm/PushT-v1` (spec/pusht.md).

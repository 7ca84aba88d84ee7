//! Dataset layout `robocap-dataset/1` (being written).

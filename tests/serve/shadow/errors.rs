//! Bad input: a `--real` that cannot be resolved or opened, a transport the dialect does not
//! speak, a real controller that sends garbage or goes silent.

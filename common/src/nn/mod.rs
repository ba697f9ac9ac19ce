//! The network library: a network is a spec plus one flat `f32` parameter slice.

//! A network's shape description: an input shape and a list of layers. Parameters live elsewhere, in one
//! flat `f32` slice whose layout the spec defines (each parameterised layer: weights, then biases).

use std::ops::Range;

use serde::{Deserialize, Serialize};

use super::NnError;
use super::fnv::Fnv1a;

/// The shape of one sample: channels × height × width. A flat vector of `n` features is `n × 1 × 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shape {
    pub c: usize,
    pub h: usize,
    pub w: usize,
}

impl Shape {
    /// A flat feature vector of `n` values.
    pub const fn flat(n: usize) -> Shape {
        Shape { c: n, h: 1, w: 1 }
    }
    /// An image of `c` channels, `h` rows and `w` columns (stored channel-major, like PyTorch's NCHW).
    pub const fn image(c: usize, h: usize, w: usize) -> Shape {
        Shape { c, h, w }
    }
    /// Number of `f32` values in one sample.
    pub const fn size(&self) -> usize {
        self.c * self.h * self.w
    }
    pub const fn is_flat(&self) -> bool {
        self.h == 1 && self.w == 1
    }
}

/// Convolution padding, as in PyTorch/TensorFlow: `Same` keeps `ceil(in / stride)` outputs (extra padding,
/// if odd, goes to the bottom/right), `Valid` uses no padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Padding {
    Same,
    Valid,
}

/// The hidden-layer nonlinearities.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    Tanh,
    Relu,
    /// ELU with alpha = 1.
    Elu,
}

/// One layer as the user writes it; the spec derives its input and output shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Layer {
    /// `y = W x + b`, `W` stored row-major `out × in` (PyTorch's layout), then `b` (`out`).
    Linear {
        out: usize,
    },
    /// Square-kernel 2-D convolution; weights `[out_channels, in_channels, kernel, kernel]`, then biases.
    Conv2d {
        out_channels: usize,
        kernel: usize,
        stride: usize,
        padding: Padding,
    },
    Act(Activation),
    /// Turns `c × h × w` into `c·h·w` features (a shape change only; memory order is unchanged).
    Flatten,
}

/// A layer with everything derived: shapes, where its parameters sit in the flat vector, padding.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayerInfo {
    pub layer: Layer,
    pub input: Shape,
    pub output: Shape,
    /// Range of this layer's weights in the flat parameter vector (empty for parameter-free layers).
    pub weights: Range<usize>,
    /// Range of this layer's biases, directly after the weights.
    pub bias: Range<usize>,
    /// Top and left zero padding of a convolution (0 otherwise).
    pub pad_top: usize,
    pub pad_left: usize,
}

impl LayerInfo {
    pub fn has_params(&self) -> bool {
        !self.weights.is_empty()
    }
    /// All parameters of the layer (weights then biases).
    pub fn params(&self) -> Range<usize> {
        self.weights.start..self.bias.end
    }
}

/// A validated network description. Build one with [`Spec::new`] and the layer methods, or [`Spec::mlp`].
/// It serialises as its input shape and layer list (for checkpoint metadata); deserialising re-validates.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "SpecDef", into = "SpecDef")]
pub struct Spec {
    input: Shape,
    layers: Vec<LayerInfo>,
    num_params: usize,
}

/// The serialised form of a [`Spec`].
#[derive(Clone, Serialize, Deserialize)]
struct SpecDef {
    input: Shape,
    layers: Vec<Layer>,
}

impl From<Spec> for SpecDef {
    fn from(s: Spec) -> SpecDef {
        SpecDef {
            input: s.input,
            layers: s.layers.iter().map(|l| l.layer).collect(),
        }
    }
}

impl TryFrom<SpecDef> for Spec {
    type Error = NnError;
    fn try_from(d: SpecDef) -> Result<Spec, NnError> {
        Spec::from_layers(d.input, &d.layers)
    }
}

/// Collects layers; [`SpecBuilder::build`] checks them and derives the shapes.
#[derive(Clone, Debug)]
pub struct SpecBuilder {
    input: Shape,
    layers: Vec<Layer>,
}

impl SpecBuilder {
    pub fn layer(mut self, layer: Layer) -> Self {
        self.layers.push(layer);
        self
    }
    pub fn linear(self, out: usize) -> Self {
        self.layer(Layer::Linear { out })
    }
    pub fn conv2d(self, out_channels: usize, kernel: usize, stride: usize, padding: Padding) -> Self {
        self.layer(Layer::Conv2d {
            out_channels,
            kernel,
            stride,
            padding,
        })
    }
    pub fn act(self, a: Activation) -> Self {
        self.layer(Layer::Act(a))
    }
    pub fn tanh(self) -> Self {
        self.act(Activation::Tanh)
    }
    pub fn relu(self) -> Self {
        self.act(Activation::Relu)
    }
    pub fn elu(self) -> Self {
        self.act(Activation::Elu)
    }
    pub fn flatten(self) -> Self {
        self.layer(Layer::Flatten)
    }
    pub fn build(self) -> Result<Spec, NnError> {
        Spec::from_layers(self.input, &self.layers)
    }
}

impl Spec {
    /// Starts a spec for samples of shape `input`.
    #[allow(clippy::new_ret_no_self)]
    pub fn new(input: Shape) -> SpecBuilder {
        SpecBuilder {
            input,
            layers: Vec::new(),
        }
    }

    /// A multilayer perceptron `input → hidden… → output` with `act` after every hidden layer and a linear
    /// output.
    pub fn mlp(input: usize, hidden: &[usize], output: usize, act: Activation) -> Result<Spec, NnError> {
        let mut b = Spec::new(Shape::flat(input));
        for &h in hidden {
            b = b.linear(h).act(act);
        }
        b.linear(output).build()
    }

    /// Checks `layers` against `input` and derives every shape and parameter range.
    pub fn from_layers(input: Shape, layers: &[Layer]) -> Result<Spec, NnError> {
        if input.size() == 0 {
            return Err(NnError::ZeroSize {
                what: "the input shape",
            });
        }
        let mut shape = input;
        let mut offset = 0;
        let mut infos = Vec::with_capacity(layers.len());
        for (index, &layer) in layers.iter().enumerate() {
            let bad = |reason: String| NnError::BadLayer { index, reason };
            let (output, n_weights, n_bias, pad_top, pad_left) = match layer {
                Layer::Linear { out } => {
                    if !shape.is_flat() {
                        return Err(bad(format!(
                            "Linear needs flat input but gets {}x{}x{}: add flatten() before it",
                            shape.c, shape.h, shape.w
                        )));
                    }
                    if out == 0 {
                        return Err(bad("Linear needs at least 1 output".into()));
                    }
                    (Shape::flat(out), out * shape.c, out, 0, 0)
                }
                Layer::Conv2d {
                    out_channels,
                    kernel,
                    stride,
                    padding,
                } => {
                    if out_channels == 0 || kernel == 0 || stride == 0 {
                        return Err(bad(
                            "Conv2d needs out_channels, kernel and stride of at least 1".into()
                        ));
                    }
                    let (oh, pt) = conv_out(shape.h, kernel, stride, padding).ok_or_else(|| {
                        bad(format!(
                            "kernel {kernel} is taller than the input height {}",
                            shape.h
                        ))
                    })?;
                    let (ow, pl) = conv_out(shape.w, kernel, stride, padding).ok_or_else(|| {
                        bad(format!(
                            "kernel {kernel} is wider than the input width {}",
                            shape.w
                        ))
                    })?;
                    let n_w = out_channels * shape.c * kernel * kernel;
                    (Shape::image(out_channels, oh, ow), n_w, out_channels, pt, pl)
                }
                Layer::Act(_) => (shape, 0, 0, 0, 0),
                Layer::Flatten => (Shape::flat(shape.size()), 0, 0, 0, 0),
            };
            let weights = offset..offset + n_weights;
            let bias = weights.end..weights.end + n_bias;
            offset = bias.end;
            infos.push(LayerInfo {
                layer,
                input: shape,
                output,
                weights,
                bias,
                pad_top,
                pad_left,
            });
            shape = output;
        }
        Ok(Spec {
            input,
            layers: infos,
            num_params: offset,
        })
    }

    pub fn input(&self) -> Shape {
        self.input
    }
    /// The shape of one output sample (the input shape for a spec without layers).
    pub fn output(&self) -> Shape {
        self.layers.last().map_or(self.input, |l| l.output)
    }
    /// Values per input sample.
    pub fn input_size(&self) -> usize {
        self.input.size()
    }
    /// Values per output sample.
    pub fn output_size(&self) -> usize {
        self.output().size()
    }
    pub fn layers(&self) -> &[LayerInfo] {
        &self.layers
    }
    /// Length of the flat parameter (and gradient, and Adam moment) vector.
    pub fn num_params(&self) -> usize {
        self.num_params
    }

    /// The network as one line, `4x1x1 [linear 64, tanh, linear 2]`: input shape and layer list (what
    /// checkpoints store, so a person can see which network a file's weights belong to).
    pub fn describe(&self) -> String {
        let s = self.input;
        let layers: Vec<String> = self
            .layers
            .iter()
            .map(|l| match l.layer {
                Layer::Linear { out } => format!("linear {out}"),
                Layer::Conv2d {
                    out_channels,
                    kernel,
                    stride,
                    padding,
                } => format!("conv {out_channels} k{kernel} s{stride} {padding:?}"),
                Layer::Act(a) => format!("{a:?}").to_lowercase(),
                Layer::Flatten => "flatten".into(),
            })
            .collect();
        format!("{}x{}x{} [{}]", s.c, s.h, s.w, layers.join(", "))
    }

    /// A stable 64-bit hash (FNV-1a) of the input shape and every layer's kind, settings and output
    /// shape: two specs whose weights are interchangeable hash alike, and a different network with the
    /// same parameter count does not. Never 0 (a weights header's "not checked").
    pub fn spec_hash(&self) -> u64 {
        self.hash_into(Fnv1a::new()).finish()
    }

    /// Feeds this spec into `h` (an actor-critic hashes its three specs in a row).
    pub(crate) fn hash_into(&self, h: Fnv1a) -> Fnv1a {
        let shape = |h: Fnv1a, s: Shape| h.usize(s.c).usize(s.h).usize(s.w);
        let mut h = shape(h.bytes(b"spec"), self.input).usize(self.layers.len());
        for l in &self.layers {
            h = match l.layer {
                Layer::Linear { out } => h.u64(1).usize(out),
                Layer::Conv2d {
                    out_channels,
                    kernel,
                    stride,
                    padding,
                } => {
                    let padding = match padding {
                        Padding::Same => 0,
                        Padding::Valid => 1,
                    };
                    h.u64(2)
                        .usize(out_channels)
                        .usize(kernel)
                        .usize(stride)
                        .u64(padding)
                }
                Layer::Act(a) => h.u64(3).u64(match a {
                    Activation::Tanh => 1,
                    Activation::Relu => 2,
                    Activation::Elu => 3,
                }),
                Layer::Flatten => h.u64(4),
            };
            h = shape(h, l.output);
        }
        h
    }
}

/// Output length and leading padding of one convolution axis, or `None` if the kernel does not fit.
fn conv_out(n: usize, k: usize, s: usize, padding: Padding) -> Option<(usize, usize)> {
    match padding {
        Padding::Valid => (n >= k).then(|| ((n - k) / s + 1, 0)),
        Padding::Same => {
            let out = n.div_ceil(s);
            let total = ((out - 1) * s + k).saturating_sub(n);
            Some((out, total / 2))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nature_cnn_shapes_and_param_count() {
        let spec = Spec::new(Shape::image(1, 100, 160))
            .conv2d(32, 8, 4, Padding::Valid)
            .relu()
            .conv2d(64, 4, 2, Padding::Valid)
            .relu()
            .conv2d(64, 3, 1, Padding::Valid)
            .relu()
            .flatten()
            .linear(512)
            .build()
            .unwrap();
        assert_eq!(spec.layers()[0].output, Shape::image(32, 24, 39));
        assert_eq!(spec.layers()[2].output, Shape::image(64, 11, 18));
        assert_eq!(spec.layers()[4].output, Shape::image(64, 9, 16));
        assert_eq!(spec.output_size(), 512);
        let n = 32 * 64 + 32 + 64 * 32 * 16 + 64 + 64 * 64 * 9 + 64 + 512 * 9216 + 512;
        assert_eq!(spec.num_params(), n);
    }

    #[test]
    fn same_padding_matches_pytorch() {
        // k3 s1: pad 1 each side; k2 s1: 0 before, 1 after (PyTorch puts the odd one at the end).
        assert_eq!(conv_out(10, 3, 1, Padding::Same), Some((10, 1)));
        assert_eq!(conv_out(10, 2, 1, Padding::Same), Some((10, 0)));
        assert_eq!(conv_out(10, 3, 2, Padding::Same), Some((5, 0)));
        assert_eq!(conv_out(9, 2, 1, Padding::Valid), Some((8, 0)));
        assert_eq!(conv_out(2, 3, 1, Padding::Valid), None);
    }

    #[test]
    fn spec_round_trips_through_json_and_is_revalidated() {
        let spec = Spec::new(Shape::image(3, 10, 10))
            .conv2d(4, 3, 1, Padding::Same)
            .relu()
            .flatten()
            .linear(5);
        let spec = spec.build().unwrap();
        let json = serde_json::to_string(&spec).unwrap();
        assert_eq!(serde_json::from_str::<Spec>(&json).unwrap(), spec);
        let bad = json.replace("\"Flatten\",", "");
        let e = serde_json::from_str::<Spec>(&bad).unwrap_err();
        assert!(e.to_string().contains("flatten()"), "{e}");
    }

    #[test]
    fn describe_names_the_shape_and_every_layer() {
        let spec = Spec::new(Shape::image(3, 10, 10))
            .conv2d(4, 3, 2, Padding::Same)
            .elu()
            .flatten()
            .linear(5)
            .build()
            .unwrap();
        assert_eq!(
            spec.describe(),
            "3x10x10 [conv 4 k3 s2 Same, elu, flatten, linear 5]"
        );
    }

    #[test]
    fn spec_hash_is_stable_and_tells_networks_of_one_size_apart() {
        let mlp = |act| Spec::mlp(4, &[64, 64], 2, act).unwrap();
        let tanh = mlp(Activation::Tanh);
        assert_eq!(tanh.spec_hash(), mlp(Activation::Tanh).spec_hash());
        assert_ne!(tanh.spec_hash(), 0);
        // Pinned: the hash is part of what actors, learners and checkpoints agree on, so it must not
        // change between builds (a change here breaks resuming every existing checkpoint by hash).
        // The value is FNV-1a of the words this file feeds in, computed independently in Python.
        assert_eq!(tanh.spec_hash(), 0xa160_39c8_0381_74de);
        // Same parameter count, another activation.
        let relu = mlp(Activation::Relu);
        assert_eq!(relu.num_params(), tanh.num_params());
        assert_ne!(relu.spec_hash(), tanh.spec_hash());
        // Same parameter count and layers, another order (activation before and after a layer).
        let a = Spec::new(Shape::flat(4))
            .linear(8)
            .tanh()
            .linear(2)
            .build()
            .unwrap();
        let b = Spec::new(Shape::flat(4))
            .tanh()
            .linear(8)
            .linear(2)
            .build()
            .unwrap();
        assert_eq!(a.num_params(), b.num_params());
        assert_ne!(a.spec_hash(), b.spec_hash());
        // Same parameter count, another input shape: 6 features, or a 1x2x3 image flattened.
        let flat = Spec::new(Shape::flat(6)).linear(3).build().unwrap();
        let image = Spec::new(Shape::image(1, 2, 3))
            .flatten()
            .linear(3)
            .build()
            .unwrap();
        assert_eq!(flat.num_params(), image.num_params());
        assert_ne!(flat.spec_hash(), image.spec_hash());
        // Same parameter count, another output shape: the same convolution at stride 1 and 2.
        let conv = |stride| {
            Spec::new(Shape::image(2, 4, 4))
                .conv2d(2, 2, stride, Padding::Valid)
                .build()
                .unwrap()
        };
        assert_eq!(conv(1).num_params(), conv(2).num_params());
        assert_ne!(conv(1).spec_hash(), conv(2).spec_hash());
    }

    #[test]
    fn bad_layers_are_named() {
        let e = Spec::new(Shape::image(3, 4, 4)).linear(5).build().unwrap_err();
        assert!(matches!(e, NnError::BadLayer { index: 0, .. }), "{e}");
        assert!(e.to_string().contains("flatten"));
        let e = Spec::new(Shape::image(3, 4, 4))
            .conv2d(2, 5, 1, Padding::Valid)
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("taller"), "{e}");
        assert!(Spec::mlp(0, &[4], 2, Activation::Tanh).is_err());
    }
}

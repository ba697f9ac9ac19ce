//! What a network reads: `f32` values, or `u8` pixels that become `x / 255` as they are packed into the
//! network's own input buffer, so a batch of frames is never copied to `f32` outside it.
//!
//! `u8` pixels come from the envs as `(H, W, C)` row-major (channels last, as Gymnasium's image spaces
//! and a frame stack's frames are); the convolutions read `(C, H, W)`, so frames of several channels
//! are reordered while they are packed. One channel is the same order either way.

use super::Shape;

/// `TO_UNIT[x] == x as f32 / 255.0`, correctly rounded: the same value an `f32` observation of `x / 255`
/// would hold, so a `u8` forward pass equals the `f32` one on those values bit for bit.
const TO_UNIT: [f32; 256] = {
    let mut t = [0.0; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = i as f32 / 255.0;
        i += 1;
    }
    t
};

/// A network input, borrowed.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Input<'a> {
    /// Sample-major `f32` (`batch × features`).
    F32(&'a [f32]),
    /// Feature-major `f32` (`features × batch`): a trunk's features feeding a head.
    F32FeatureMajor(&'a [f32]),
    /// Sample-major `u8` pixels, read as `x / 255`.
    U8(&'a [u8]),
}

impl Input<'_> {
    pub(crate) fn len(&self) -> usize {
        match self {
            Input::F32(x) | Input::F32FeatureMajor(x) => x.len(),
            Input::U8(x) => x.len(),
        }
    }

    /// The values, if this is a feature-major input.
    pub(crate) fn feature_major(&self) -> Option<&[f32]> {
        match self {
            Input::F32FeatureMajor(x) => Some(x),
            _ => None,
        }
    }

    /// Writes values `at..at + out.len()` into `out`, as `f32` (a `u8` scaled by 1/255). `at` and
    /// `out.len()` are whole samples of `sample`; `u8` images of several channels go from the envs'
    /// `(H, W, C)` to the convolutions' `(C, H, W)` on the way.
    #[inline]
    pub(crate) fn pack(&self, at: usize, out: &mut [f32], sample: Shape) {
        match self {
            Input::F32(x) | Input::F32FeatureMajor(x) => out.copy_from_slice(&x[at..at + out.len()]),
            Input::U8(x) if sample.c > 1 && !sample.is_flat() => {
                let (c, hw) = (sample.c, sample.h * sample.w);
                let src = &x[at..at + out.len()];
                for (o, s) in out.chunks_exact_mut(c * hw).zip(src.chunks_exact(c * hw)) {
                    for (p, px) in s.chunks_exact(c).enumerate() {
                        for (ch, &v) in px.iter().enumerate() {
                            o[ch * hw + p] = TO_UNIT[v as usize];
                        }
                    }
                }
            }
            Input::U8(x) => {
                let n = out.len();
                for (o, &v) in out.iter_mut().zip(&x[at..at + n]) {
                    *o = TO_UNIT[v as usize];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u8_values_become_the_same_floats_as_dividing_by_255() {
        let bytes: Vec<u8> = (0..=255).collect();
        let mut out = vec![0.0; 256];
        Input::U8(&bytes).pack(0, &mut out, Shape::flat(256));
        for (x, y) in bytes.iter().zip(&out) {
            assert_eq!(y.to_bits(), (*x as f32 / 255.0).to_bits());
        }
        assert_eq!((out[0], out[255]), (0.0, 1.0));
    }

    #[test]
    fn frames_of_several_channels_become_channel_major() {
        // Two samples of 2 x 3 pixels, 2 channels: the value encodes (sample, pixel, channel).
        let (c, hw) = (2, 6);
        let bytes: Vec<u8> = (0..2 * hw * c).map(|i| i as u8).collect();
        let mut out = vec![0.0; bytes.len()];
        Input::U8(&bytes).pack(0, &mut out, Shape::image(c, 2, 3));
        for s in 0..2 {
            for p in 0..hw {
                for ch in 0..c {
                    let want = bytes[(s * hw + p) * c + ch] as f32 / 255.0;
                    assert_eq!(
                        out[s * hw * c + ch * hw + p],
                        want,
                        "sample {s} pixel {p} channel {ch}"
                    );
                }
            }
        }
        // From a later sample on, as the conv stack packs sample by sample.
        let mut one = vec![0.0; hw * c];
        Input::U8(&bytes).pack(hw * c, &mut one, Shape::image(c, 2, 3));
        assert_eq!(one, out[hw * c..]);
    }
}

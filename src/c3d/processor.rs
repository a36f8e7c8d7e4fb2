//! Number encodings of the three C3D processor types: Intel (little-endian IEEE), DEC (VAX:
//! little-endian integers, F-floating reals) and MIPS (big-endian IEEE).

use serde::Serialize;

/// The processor type of a C3D file: byte 4 of the parameter section header (84, 85, 86).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Processor {
    /// Intel (PC): little-endian integers, IEEE-754 floats.
    Intel,
    /// DEC (VAX): little-endian integers, VAX F-floating reals.
    Dec,
    /// MIPS (SGI): big-endian integers and IEEE-754 floats.
    Mips,
}

impl Processor {
    /// Decode the processor byte of the parameter header (83 + 1, 2 or 3).
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            84 => Some(Self::Intel),
            85 => Some(Self::Dec),
            86 => Some(Self::Mips),
            _ => None,
        }
    }

    /// The processor byte written to the parameter header.
    pub fn code(self) -> u8 {
        match self {
            Self::Intel => 84,
            Self::Dec => 85,
            Self::Mips => 86,
        }
    }

    /// A signed 16-bit integer from two bytes.
    #[inline]
    pub fn i16(self, b: [u8; 2]) -> i16 {
        match self {
            Self::Intel | Self::Dec => i16::from_le_bytes(b),
            Self::Mips => i16::from_be_bytes(b),
        }
    }

    /// An unsigned 16-bit integer from two bytes.
    #[inline]
    pub fn u16(self, b: [u8; 2]) -> u16 {
        self.i16(b) as u16
    }

    /// A 32-bit real from four bytes. DEC F-floating is IEEE with the 16-bit halves swapped, an
    /// exponent bias of 128 instead of 127 and the hidden bit after the binary point, which
    /// together make it four times the IEEE value of the swapped bytes; exponent 0 is zero.
    #[inline]
    pub fn f32(self, b: [u8; 4]) -> f32 {
        match self {
            Self::Intel => f32::from_le_bytes(b),
            Self::Mips => f32::from_be_bytes(b),
            Self::Dec => {
                let swapped = [b[2], b[3], b[0], b[1]];
                let bits = u32::from_le_bytes(swapped);
                if bits & 0x7f80_0000 == 0 {
                    // Exponent 0: true zero (a set sign bit would be VAX's reserved operand).
                    0.0
                } else {
                    f32::from_bits(bits) / 4.0
                }
            }
        }
    }

    /// Encode a signed 16-bit integer.
    pub fn i16_bytes(self, v: i16) -> [u8; 2] {
        match self {
            Self::Intel | Self::Dec => v.to_le_bytes(),
            Self::Mips => v.to_be_bytes(),
        }
    }

    /// Encode a 32-bit real (DEC: the inverse of [`Processor::f32`]).
    pub fn f32_bytes(self, v: f32) -> [u8; 4] {
        match self {
            Self::Intel => v.to_le_bytes(),
            Self::Mips => v.to_be_bytes(),
            Self::Dec => {
                if v == 0.0 {
                    return [0; 4];
                }
                let b = (v * 4.0).to_le_bytes();
                [b[2], b[3], b[0], b[1]]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dec_floats_round_trip_and_match_known_encodings() {
        // 1.0 in VAX F-floating is the word pair 0x4080, 0x0000 (little-endian words).
        assert_eq!(Processor::Dec.f32([0x80, 0x40, 0x00, 0x00]), 1.0);
        assert_eq!(Processor::Dec.f32([0x00, 0x00, 0x00, 0x00]), 0.0);
        for v in [1.0f32, -2.5, 0.083_333_336, 1234.5678, -1.0e-3, 50.0] {
            for p in [Processor::Intel, Processor::Dec, Processor::Mips] {
                assert_eq!(p.f32(p.f32_bytes(v)), v, "{p:?} {v}");
            }
        }
    }

    #[test]
    fn integers_follow_the_processor_byte_order() {
        assert_eq!(Processor::Intel.i16([0x01, 0x02]), 0x0201);
        assert_eq!(Processor::Dec.i16([0x01, 0x02]), 0x0201);
        assert_eq!(Processor::Mips.i16([0x01, 0x02]), 0x0102);
        assert_eq!(Processor::Intel.u16([0xff, 0xff]), 65535);
        assert_eq!(Processor::from_code(85), Some(Processor::Dec));
        assert_eq!(Processor::from_code(83), None);
    }
}

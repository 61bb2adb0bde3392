//! The IIO buffer's scan layout (Documentation/ABI/testing/sysfs-bus-iio, "scan_elements"): each
//! enabled element has an `_index` (order in the scan) and a `_type` such as `le:s16/16>>0`
//! (endianness, signedness, real bits / storage bits, right shift). Elements are laid out in
//! index order, each aligned to its own storage size, and the scan is padded to a multiple of the
//! largest one; `in_timestamp` is an `s64` in ns on the device's `current_timestamp_clock`.

/// One element's `_type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanType {
    /// Big-endian (`be`), else little-endian.
    pub big_endian: bool,
    /// Signed (`s`), else unsigned (`u`).
    pub signed: bool,
    /// Bits that carry the value.
    pub real_bits: u32,
    /// Bits the element occupies (8, 16, 32 or 64).
    pub storage_bits: u32,
    /// Right shift before masking to `real_bits`.
    pub shift: u32,
}

impl ScanType {
    /// Parses `le:s16/16>>0`; repeated elements (`X2`) are refused.
    pub fn parse(text: &str) -> Result<Self, String> {
        let t = text.trim();
        let bad = || format!("scan element type {t:?}: expected like le:s16/16>>0");
        let (endian, rest) = t.split_once(':').ok_or_else(bad)?;
        let big_endian = match endian {
            "be" => true,
            "le" => false,
            _ => return Err(bad()),
        };
        let signed = match rest.as_bytes().first() {
            Some(b's') => true,
            Some(b'u') => false,
            _ => return Err(bad()),
        };
        let (bits, shift) = rest[1..].split_once(">>").ok_or_else(bad)?;
        let (real, storage) = bits.split_once('/').ok_or_else(bad)?;
        if storage.contains('X') {
            return Err(format!(
                "scan element type {t:?}: repeated elements are not supported"
            ));
        }
        let real_bits: u32 = real.parse().map_err(|_| bad())?;
        let storage_bits: u32 = storage.parse().map_err(|_| bad())?;
        let shift: u32 = shift.parse().map_err(|_| bad())?;
        if !matches!(storage_bits, 8 | 16 | 32 | 64)
            || real_bits == 0
            || real_bits + shift > storage_bits
        {
            return Err(bad());
        }
        Ok(Self {
            big_endian,
            signed,
            real_bits,
            storage_bits,
            shift,
        })
    }

    /// Bytes the element occupies.
    pub fn bytes(&self) -> usize {
        (self.storage_bits / 8) as usize
    }

    /// The element's value from its bytes (`bytes.len() == self.bytes()`).
    pub fn decode(&self, bytes: &[u8]) -> i64 {
        let mut raw: u64 = 0;
        if self.big_endian {
            for &b in bytes {
                raw = (raw << 8) | u64::from(b);
            }
        } else {
            for &b in bytes.iter().rev() {
                raw = (raw << 8) | u64::from(b);
            }
        }
        raw >>= self.shift;
        if self.real_bits < 64 {
            raw &= (1u64 << self.real_bits) - 1;
            if self.signed && raw & (1u64 << (self.real_bits - 1)) != 0 {
                raw |= !((1u64 << self.real_bits) - 1);
            }
        }
        raw as i64
    }

    /// Encodes `v` as the element's bytes (for the tests' fake devices).
    pub fn encode(&self, v: i64, out: &mut [u8]) {
        let mut raw = (v as u64) << self.shift;
        let n = self.bytes();
        if self.big_endian {
            for i in (0..n).rev() {
                out[i] = raw as u8;
                raw >>= 8;
            }
        } else {
            for b in out.iter_mut().take(n) {
                *b = raw as u8;
                raw >>= 8;
            }
        }
    }
}

/// Where each enabled element sits in a scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanLayout {
    /// (name, index, type, byte offset), in index order.
    pub elements: Vec<(String, u32, ScanType, usize)>,
    /// Bytes per scan.
    pub size: usize,
}

impl ScanLayout {
    /// Lays out the enabled elements `(name, index, type)`.
    pub fn new(mut enabled: Vec<(String, u32, ScanType)>) -> Self {
        enabled.sort_by_key(|e| e.1);
        let mut offset: usize = 0;
        let mut largest: usize = 1;
        let mut elements = Vec::with_capacity(enabled.len());
        for (name, index, ty) in enabled {
            let n = ty.bytes();
            offset = offset.div_ceil(n) * n;
            elements.push((name, index, ty, offset));
            offset += n;
            largest = largest.max(n);
        }
        Self {
            elements,
            size: offset.div_ceil(largest) * largest,
        }
    }

    /// Offset and type of the element `name`.
    pub fn find(&self, name: &str) -> Option<(usize, ScanType)> {
        self.elements
            .iter()
            .find(|e| e.0 == name)
            .map(|e| (e.3, e.2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn types_parse_and_decode_both_endians_and_signs() {
        let t = ScanType::parse("be:s16/16>>0").expect("valid");
        assert_eq!(t.decode(&[0xFF, 0xFE]), -2);
        let t = ScanType::parse("le:s12/16>>4\n").expect("valid");
        // 12-bit −1 left-aligned in 16 bits: 0xFFF0 little-endian.
        assert_eq!(t.decode(&[0xF0, 0xFF]), -1);
        let mut b = [0u8; 2];
        t.encode(-300, &mut b);
        assert_eq!(t.decode(&b), -300);
        let t = ScanType::parse("le:s64/64>>0").expect("timestamp");
        let mut b = [0u8; 8];
        t.encode(1_234_567_890_123, &mut b);
        assert_eq!(t.decode(&b), 1_234_567_890_123);
        let t = ScanType::parse("le:u8/8>>0").expect("u8");
        assert_eq!(t.decode(&[200]), 200);
        assert!(ScanType::parse("le:s16/16X2>>0").is_err());
        assert!(ScanType::parse("xx:s16/16>>0").is_err());
        assert!(ScanType::parse("le:s20/16>>0").is_err());
    }

    #[test]
    fn layout_aligns_each_element_and_pads_the_scan() {
        let s16 = ScanType::parse("be:s16/16>>0").expect("s16");
        let s64 = ScanType::parse("le:s64/64>>0").expect("s64");
        // mpu6050: accel x y z, temp off, gyro x y z, timestamp → 12 bytes of data, ts at 16, 24.
        let l = ScanLayout::new(vec![
            ("in_timestamp".into(), 7, s64),
            ("in_accel_x".into(), 0, s16),
            ("in_accel_y".into(), 1, s16),
            ("in_accel_z".into(), 2, s16),
            ("in_anglvel_x".into(), 4, s16),
            ("in_anglvel_y".into(), 5, s16),
            ("in_anglvel_z".into(), 6, s16),
        ]);
        assert_eq!(l.find("in_anglvel_x").map(|f| f.0), Some(6));
        assert_eq!(l.find("in_timestamp").map(|f| f.0), Some(16));
        assert_eq!(l.size, 24);
        let l = ScanLayout::new(vec![("in_anglvel_x".into(), 0, s16)]);
        assert_eq!(l.size, 2);
    }
}

//! A fixed-capacity FIFO of `Copy` items for the real-time path: pushing into a full ring
//! drops the new item and counts it, so nothing ever allocates or blocks.

/// FIFO with `N` slots.
#[derive(Debug, Clone)]
pub struct Ring<T: Copy, const N: usize> {
    items: [Option<T>; N],
    head: usize,
    len: usize,
    dropped: u64,
}

impl<T: Copy, const N: usize> Default for Ring<T, N> {
    fn default() -> Self {
        Self {
            items: [None; N],
            head: 0,
            len: 0,
            dropped: 0,
        }
    }
}

impl<T: Copy, const N: usize> Ring<T, N> {
    /// Appends `item`; returns false (and counts a drop) when full.
    pub fn push(&mut self, item: T) -> bool {
        if self.len == N {
            self.dropped += 1;
            return false;
        }
        self.items[(self.head + self.len) % N] = Some(item);
        self.len += 1;
        true
    }

    /// Removes the oldest item.
    pub fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let item = self.items[self.head].take();
        self.head = (self.head + 1) % N;
        self.len -= 1;
        item
    }

    /// Items waiting.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Nothing waiting.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Pushes refused because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_order_wraparound_and_drop_count() {
        let mut r: Ring<u32, 3> = Ring::default();
        assert!(r.push(1) && r.push(2) && r.push(3));
        assert!(!r.push(4));
        assert_eq!(r.dropped(), 1);
        assert_eq!(r.pop(), Some(1));
        assert!(r.push(5));
        assert_eq!(
            [r.pop(), r.pop(), r.pop(), r.pop()],
            [Some(2), Some(3), Some(5), None]
        );
        assert!(r.is_empty());
    }
}

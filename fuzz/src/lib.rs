//! Helpers shared by the fuzz targets: splitting an input into a chunking plan and a payload.

/// Splits `data` into chunk sizes and the payload: the first byte seeds a small generator that
/// picks every chunk length (1..=`max`), so one input explores one chunking of the rest.
pub fn chunking(data: &[u8], max: usize) -> (Vec<usize>, &[u8]) {
    let Some((&seed, payload)) = data.split_first() else {
        return (Vec::new(), data);
    };
    let mut state = 0x9E37_79B9u32 ^ (seed as u32).wrapping_mul(0x0101_0101);
    let mut sizes = Vec::new();
    let mut left = payload.len();
    while left > 0 {
        // xorshift32
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        let n = if seed & 1 == 0 {
            // Mostly tiny chunks.
            1 + (state as usize % 4)
        } else {
            1 + (state as usize % max.max(1))
        };
        let n = n.min(left);
        sizes.push(n);
        left -= n;
    }
    (sizes, payload)
}

/// The payload cut into the chunks [`chunking`] chose.
pub fn chunks<'a>(sizes: &'a [usize], payload: &'a [u8]) -> impl Iterator<Item = &'a [u8]> + 'a {
    let mut at = 0;
    sizes.iter().map(move |&n| {
        let c = &payload[at..at + n];
        at += n;
        c
    })
}

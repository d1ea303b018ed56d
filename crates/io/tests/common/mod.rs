//! Seeded mutation of valid input files for the readers' fuzz tests.

/// Cases per fuzz test: `AOIFUSION_FUZZ_CASES`, 300 by default (the longer run of
/// docs/results/pipeline-library.md sets it).
pub fn fuzz_cases() -> usize {
    std::env::var("AOIFUSION_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

/// A small seeded generator, so that the fuzz cases are the same on every run.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Mutates one file of a valid recording: truncation, a byte flip, two columns swapped, or a
/// huge or tiny number in a cell.
pub fn mutate(text: &str, rng: &mut Lcg) -> String {
    let mut bytes = text.as_bytes().to_vec();
    match rng.below(5) {
        0 => {
            let cut = rng.below(bytes.len());
            bytes.truncate(cut);
        }
        1 => {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(bytes.len());
                bytes[i] ^= 1 << rng.below(8);
            }
        }
        2 => {
            let lines: Vec<String> = text
                .lines()
                .map(|l| {
                    let mut f: Vec<&str> = l.split(',').collect();
                    if f.len() > 1 {
                        f.swap(0, 1);
                    }
                    f.join(",")
                })
                .collect();
            return lines.join("\n");
        }
        _ => {
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let k = 1 + rng.below(lines.len().saturating_sub(1));
            if let Some(line) = lines.get_mut(k) {
                let mut f: Vec<String> = line.split(',').map(String::from).collect();
                let j = rng.below(f.len());
                f[j] = [
                    "1e308",
                    "-1e308",
                    "1e-320",
                    "inf",
                    "99999999999999999999",
                    "-0",
                ][rng.below(6)]
                .to_string();
                *line = f.join(",");
            }
            return lines.join("\n");
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

//! One channel's samples as a reader received them, judged by their
//! `Header.seq` against lockstep delivery.

/// Where one channel's recorded `seqs` (in order) break lockstep delivery:
/// each publisher instance (a seq back to 0 starts the next) without a gap,
/// but for the one loss iceoryx2 allows. A reader that has not received
/// since the instance appeared holds its first `buffer` samples and misses
/// a run right after them (docs/runtime.md). Returns the breaks and the
/// samples missed that way.
pub fn lockstep_seq_breaks(seqs: &[u64], buffer: u64) -> (Vec<String>, u64) {
    let mut breaks = Vec::new();
    let mut late_attach_missed = 0;
    let mut instance_from_zero = seqs.first() == Some(&0);
    let mut gap_in_instance = false;
    for pair in seqs.windows(2) {
        let (before, after) = (pair[0], pair[1]);
        if after == before + 1 {
            continue;
        }
        if after == 0 {
            instance_from_zero = true;
            gap_in_instance = false;
        } else if after > before && instance_from_zero && !gap_in_instance && before + 1 == buffer {
            late_attach_missed += after - before - 1;
            gap_in_instance = true;
        } else {
            breaks.push(format!("seq {after} after {before}"));
        }
    }
    (breaks, late_attach_missed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_late_attach_right_after_the_buffer_is_allowed() {
        let check = |seqs: &[u64]| lockstep_seq_breaks(seqs, 4);
        assert_eq!(check(&[0, 1, 2, 3, 4, 5]), (vec![], 0));
        assert_eq!(check(&[0, 1, 2, 3, 6, 7]), (vec![], 2), "late attach");
        assert_eq!(
            check(&[0, 1, 2, 3, 6, 0, 1, 2, 3, 5]),
            (vec![], 3),
            "and again for a restarted instance"
        );
        assert_eq!(
            check(&[0, 1, 2, 4]).0,
            ["seq 4 after 2"],
            "before the buffer"
        );
        assert_eq!(
            check(&[0, 1, 2, 3, 5, 7]).0,
            ["seq 7 after 5"],
            "a second gap"
        );
        assert_eq!(
            check(&[5, 6, 7, 8, 10]).0.len(),
            1,
            "an instance not seen from 0"
        );
        assert_eq!(
            check(&[0, 1, 2, 3, 2]).0,
            ["seq 2 after 3"],
            "back, not to 0"
        );
    }
}

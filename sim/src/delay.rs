//! A fixed delay of whole steps: what went in `n` steps ago comes out. The steering servo's dead time,
//! the controller's pose latency and the late covariance are all one.

/// The last `steps` values put in, as a ring: [`DelayLine::exchange`] takes the oldest out and puts the
/// new one in its slot, so a step costs one read and one write whatever the delay (a queue pushed and
/// popped per step pays its bookkeeping on every one).
#[derive(Debug, Clone)]
pub(crate) struct DelayLine<T> {
    steps: usize,
    /// What comes out before `steps` steps have passed; `None`: the first value put in.
    before: Option<T>,
    /// Empty until the first step.
    values: Vec<T>,
    /// The slot of the oldest value.
    oldest: usize,
}

impl<T: Copy> DelayLine<T> {
    /// A delay of `steps` steps, as if `before` had gone in on each of the steps before the first.
    pub(crate) fn new(steps: usize, before: T) -> Self {
        Self { steps, before: Some(before), values: Vec::new(), oldest: 0 }
    }

    /// A delay of `steps` steps that gives the first value put in until the delay has passed.
    pub(crate) fn holding_first(steps: usize) -> Self {
        Self { steps, before: None, values: Vec::new(), oldest: 0 }
    }

    /// Puts `value` in and returns the value put in `steps` steps ago (`value` itself with no delay).
    #[inline(always)]
    pub(crate) fn exchange(&mut self, value: T) -> T {
        if self.values.len() < self.steps {
            self.values = vec![self.before.unwrap_or(value); self.steps];
        }
        let Some(slot) = self.values.get_mut(self.oldest) else { return value };
        let delayed = std::mem::replace(slot, value);
        self.oldest = if self.oldest + 1 == self.steps { 0 } else { self.oldest + 1 };
        delayed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_come_out_after_their_delay_in_order() {
        for steps in 0..5 {
            let mut line = DelayLine::new(steps, -1);
            let out: Vec<i32> = (0..12).map(|i| line.exchange(i)).collect();
            let expected: Vec<i32> = (0..12).map(|i| if i < steps as i32 { -1 } else { i - steps as i32 }).collect();
            assert_eq!(out, expected, "{steps} steps");
            let mut line = DelayLine::holding_first(steps);
            let out: Vec<i32> = (10..22).map(|i| line.exchange(i)).collect();
            let expected: Vec<i32> = (10..22).map(|i| (i - steps as i32).max(10)).collect();
            assert_eq!(out, expected, "{steps} steps, holding the first");
        }
    }
}

//! The order in which a fit's per-trace work is handed to the threads: longest first.
//!
//! Why it matters: a fit's parallel phases (a residual evaluation, a sensitivity
//! Jacobian) have one task per trace, and a fit has few traces — four, typically, for two
//! cores — whose costs differ by 5× (a valve switch takes many more steps than a constant
//! speed run). Handed out in file order, the two cheap traces finish together and the two
//! dear ones then run one after the other on the first free thread and on nothing else
//! (measured on rig A's 4-trace fit: a Jacobian phase waited 10.2 ms where 8.1 ms is the
//! longest-first bound). Ordering by cost is the classic longest-processing-time rule.
//!
//! The cost of a trace is the number of accepted steps of its last adaptive run, which the
//! residual evaluations report ([`TraceOrder::learn`]). Only *when* each task runs depends
//! on it: results are always returned in trace order, so a fit's bytes do not.

use rayon::prelude::*;
use std::sync::Mutex;

/// The traces' hand-out order, most expensive first (index order until a run has taught
/// it otherwise).
#[derive(Debug)]
pub struct TraceOrder {
    order: Mutex<Vec<usize>>,
}

impl TraceOrder {
    /// `n` traces, in index order.
    pub fn new(n: usize) -> TraceOrder {
        TraceOrder {
            order: Mutex::new((0..n).collect()),
        }
    }

    /// Re-orders by the traces' costs (`steps[k]`, trace k's accepted steps), largest
    /// first, ties in index order.
    pub fn learn(&self, steps: &[usize]) {
        let mut order: Vec<usize> = (0..steps.len()).collect();
        order.sort_by(|&a, &b| steps[b].cmp(&steps[a]).then(a.cmp(&b)));
        *self.order.lock().unwrap_or_else(|e| e.into_inner()) = order;
    }

    /// The current order.
    pub fn get(&self) -> Vec<usize> {
        self.order.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// `f(k)` for every trace `k`, run in parallel longest first, returned in trace order.
    pub fn map<T, F>(&self, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(usize) -> T + Sync,
    {
        let n = self.get().len();
        self.map_with((0..n).map(|_| ()).collect(), |k, ()| f(k))
    }

    /// [`TraceOrder::map`] where task `k` also owns `data[k]` (e.g. its rows of a shared
    /// matrix, as disjoint mutable slices, so that a worker writes its results in place).
    pub fn map_with<D, T, F>(&self, data: Vec<D>, f: F) -> Vec<T>
    where
        D: Send,
        T: Send,
        F: Fn(usize, D) -> T + Sync,
    {
        let order = self.get();
        assert_eq!(data.len(), order.len(), "one datum per trace");
        let mut data: Vec<Option<D>> = data.into_iter().map(Some).collect();
        let tasks: Vec<(usize, D)> = order
            .iter()
            .map(|&k| (k, data[k].take().expect("every trace is in the order once")))
            .collect();
        let done: Vec<(usize, T)> = tasks.into_par_iter().map(|(k, d)| (k, f(k, d))).collect();
        let mut out: Vec<Option<T>> = (0..order.len()).map(|_| None).collect();
        for (k, v) in done {
            out[k] = Some(v);
        }
        out.into_iter()
            .map(|v| v.expect("every trace is in the order once"))
            .collect()
    }
}

impl Clone for TraceOrder {
    fn clone(&self) -> TraceOrder {
        TraceOrder {
            order: Mutex::new(self.get()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_trace_order_whatever_the_hand_out_order() {
        let o = TraceOrder::new(5);
        assert_eq!(o.get(), vec![0, 1, 2, 3, 4]);
        o.learn(&[10, 700, 10, 5000, 300]);
        // Largest first, the tie (traces 0 and 2) in index order.
        assert_eq!(o.get(), vec![3, 1, 4, 0, 2]);
        let squares = o.map(|k| k * k);
        assert_eq!(squares, vec![0, 1, 4, 9, 16]);
        let mut cells = [0usize; 5];
        let slots: Vec<&mut usize> = cells.iter_mut().collect();
        let seen = o.map_with(slots, |k, slot| {
            *slot = 10 + k;
            k
        });
        assert_eq!(seen, vec![0, 1, 2, 3, 4]);
        assert_eq!(cells, [10, 11, 12, 13, 14]);
        assert_eq!(o.clone().get(), o.get());
    }
}

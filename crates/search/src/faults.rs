//! What a search does when its engine fails: the fault costs the step it
//! happens in, and the search goes on.
//!
//! - An error of the model (an SCF that does not converge, a dead worker,
//!   a worker killed at `[potential] timeout` because it hung) and a NaN or
//!   infinite energy or force end that step's relaxation with a
//!   [`relax::RelaxError`]; the step is recorded with it in `error`
//!   (`steps.jsonl`), counted in `failed_steps`, and nothing of it enters
//!   the store or the checkpoint.
//! - A panic in a walker's step (in the model or in the search's own code)
//!   is caught at the step boundary (`catch_panic`) and recorded the same
//!   way, as `panic: MESSAGE`. A panic while the start is relaxed, before
//!   any step, has no step to cost: the search ends with
//!   [`crate::SearchError::StartPanicked`], naming it.
//! - [`DEFAULT_MAX_ENGINE_FAILURES`] (`[search] max_engine_failures`)
//!   consecutive steps whose model failed or that panicked stop the search
//!   after its outputs and checkpoint are written
//!   ([`crate::SearchError::EngineFailures`], naming the last error), so
//!   `--resume` continues once the engine works again. Steps lost to the
//!   optimizer (not converged, diverged) or to a move that cannot be made
//!   are not engine failures and never stop a search.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::basin::StepRecord;

/// Consecutive steps whose model failed after which a search stops, unless set otherwise.
pub const DEFAULT_MAX_ENGINE_FAILURES: u32 = 20;

/// Run `work`, turning a panic into its message. The state `work` touched
/// is used on only as far as the step's outcome is thrown away: a walker's
/// state changes only in the merge, after its step has returned.
pub(crate) fn catch_panic<T>(work: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(work)).map_err(|payload| panic_message(payload.as_ref()))
}

/// The text a panic was raised with (`panic!("…")` gives a `&str` or a `String`).
fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|text| (*text).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// The last error among a round's records: what a search that stops names.
pub(crate) fn last_error(records: &[StepRecord]) -> String {
    records
        .iter()
        .rev()
        .find_map(|r| r.error.clone())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_its_message_and_a_value_passes() {
        assert_eq!(catch_panic(|| 3), Ok(3));
        assert_eq!(
            catch_panic(|| -> u8 { panic!("engine exploded") }),
            Err("engine exploded".to_string())
        );
        let n = 7;
        assert_eq!(
            catch_panic(|| -> u8 { panic!("step {n}") }),
            Err("step 7".to_string())
        );
    }
}

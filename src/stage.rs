//! The shape every processing stage has, so the pipeline can run any of them on a thread and tests
//! can drive them directly.

/// One step of the data's way: takes items of one type, emits items of another.
pub trait Stage: Send {
    type In: Send;
    type Out: Send;
    /// Handles one input; pushes zero or more outputs.
    fn process(&mut self, input: Self::In, out: &mut Vec<Self::Out>);
    /// End of stream: emit what is still held.
    fn finish(&mut self, _out: &mut Vec<Self::Out>) {}
}

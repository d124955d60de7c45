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

/// Two stages run as one, on one thread: what `first` emits goes straight into `then`.
pub struct Chain<A: Stage, B: Stage<In = A::Out>> {
    pub first: A,
    pub then: B,
    between: Vec<A::Out>,
}

impl<A: Stage, B: Stage<In = A::Out>> Chain<A, B> {
    pub fn new(first: A, then: B) -> Self {
        Self { first, then, between: Vec::new() }
    }
}

impl<A: Stage, B: Stage<In = A::Out>> Stage for Chain<A, B> {
    type In = A::In;
    type Out = B::Out;
    fn process(&mut self, input: A::In, out: &mut Vec<B::Out>) {
        self.first.process(input, &mut self.between);
        self.between.drain(..).for_each(|x| self.then.process(x, out));
    }
    fn finish(&mut self, out: &mut Vec<B::Out>) {
        self.first.finish(&mut self.between);
        self.between.drain(..).for_each(|x| self.then.process(x, out));
        self.then.finish(out);
    }
}

/// A stage that may be left out: without one, items pass unchanged.
impl<T: Send, S: Stage<In = T, Out = T>> Stage for Option<S> {
    type In = T;
    type Out = T;
    fn process(&mut self, input: T, out: &mut Vec<T>) {
        match self {
            Some(s) => s.process(input, out),
            None => out.push(input),
        }
    }
    fn finish(&mut self, out: &mut Vec<T>) {
        if let Some(s) = self {
            s.finish(out);
        }
    }
}

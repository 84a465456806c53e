pub struct SoftRenderer;

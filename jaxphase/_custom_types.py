from jaxtyping import Array, ArrayLike, Float, Int

Scalar = Float[Array, ""]
ScalarLike = float | Float[ArrayLike, ""]
State = Float[Array, " n"]
States = Float[Array, "*batch n"]
Phase = Float[Array, " *batch"]
Status = Int[Array, " *batch"]

__all__ = ["Array", "ArrayLike", "Float", "Int", "Scalar", "ScalarLike", "State", "States", "Phase"]

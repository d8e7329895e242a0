"""The paper's distributed controller: pure numpy (+ OSQP for the reference QP path), no I/O."""

<!--
  The cup scenes' contact solve, over common.xml's 6 Newton iterations: a held object pressed
  onto a cup rim needs a converged solve, or the unfinished answer throws the object or tips
  both cups (BENCHMARKS.md, "What throws an object"). Stacking, with no rim, keeps 6.
-->
<mujocoinclude>
  <option iterations="30" ls_iterations="30"/>
</mujocoinclude>

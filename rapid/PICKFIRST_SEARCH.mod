MODULE PICKFIRST_SEARCH

!////////////////////////////////////////////////////////////////////////////////
!// pickfirst extension to open_abb's SERVER.mod: instruction code 40, a guarded
!// move (SearchL on a digital input). See docs/protocols/abb-rapid.md.
!//
!//   request  "40 x y z q1 q2 q3 q4 #"        mm, quaternion scalar first, in the
!//                                            current work object, current tool
!//   reply    "40 1 <hit> x y z q1 q2 q3 q4"  hit 1: the contact input rose and the
!//                                            robot stopped; 0: it reached the
!//                                            target without contact. x..q4: the
!//                                            pose where the robot stopped.
!//
!// Install:
!//  1. Load this module into the task that runs SERVER.mod (same task: the PERS
!//     data below are SERVER.mod's own).
!//  2. Name your contact sensor's digital input: replace diPickfirstContact below
!//     (e.g. a vacuum switch, a compliance sensor, a force threshold output).
!//  3. Add this case to SERVER.mod's "TEST instructionCode" block, e.g. after
!//     CASE 9:
!//
!//         CASE 40: !pickfirst guarded move (SearchL), PICKFIRST_SEARCH.mod
!//             IF nParams = 7 THEN
!//                 PickfirstSearch params, addString;
!//                 ok := SERVER_OK;
!//             ELSE
!//                 ok := SERVER_BAD_MSG;
!//             ENDIF
!//
!// A motion error other than "no hit" (collision, limits) is raised to SERVER.mod,
!// whose error handler closes the socket: the driver reports an arm fault.
!////////////////////////////////////////////////////////////////////////////////

!// SERVER.mod's data (PERS of one name are one object in the task)
PERS tooldata currentTool;
PERS wobjdata currentWobj;
PERS speeddata currentSpeed;

PROC PickfirstSearch(num params{*}, INOUT string reply)
    VAR robtarget toPoint;
    VAR robtarget hitPoint;
    VAR robtarget stopPoint;
    VAR jointtarget here;
    VAR num hit := 0;

    here := CJointT();
    toPoint := [[params{1},params{2},params{3}],
                [params{4},params{5},params{6},params{7}],
                [0,0,0,0],
                here.extax];
    IF DInput(diPickfirstContact) = 1 THEN
        !// already in contact: do not move
        hit := 1;
    ELSE
        hit := 1;
        !// \Stop: stiff stop on the rising edge; ERR_WHLSEARCH if the target is reached without one
        SearchL \Stop, diPickfirstContact \PosFlank, hitPoint, toPoint, currentSpeed, currentTool \WObj:=currentWobj;
    ENDIF
    stopPoint := CRobT(\Tool:=currentTool \WObj:=currentWobj);
    reply := NumToStr(hit,0) + " ";
    reply := reply + NumToStr(stopPoint.trans.x,2) + " ";
    reply := reply + NumToStr(stopPoint.trans.y,2) + " ";
    reply := reply + NumToStr(stopPoint.trans.z,2) + " ";
    reply := reply + NumToStr(stopPoint.rot.q1,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q2,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q3,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q4,4);
ERROR
    IF ERRNO = ERR_WHLSEARCH THEN
        !// no contact on the way: the robot is at toPoint; go on after SearchL
        hit := 0;
        TRYNEXT;
    ENDIF
    RAISE;
ENDPROC

ENDMODULE
